"""Parallel tendon columns merged (ftm_jax.metrics.spec.merge_parallel_tendons): the merged spec's
torque polytope is the original one (its support function, computed independently from the
original columns, agrees), so FI, every peak force and R(P_acc) agree with the unmerged spec's to
rounding; the merged intervals are the ones derived by hand; specs whose tendons must stay apart
are returned unchanged."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ftm_jax
from ftm_jax.metrics import assess_batch
from ftm_jax.metrics import presets as o
from ftm_jax.metrics.spec import merge_parallel_tendons


def _support(c, lo, hi, a):
  """h(a) = max over f in [lo, hi]^n of a . C f = sum_k (a . C_k) mid_k + |a . C_k| half_k."""
  ac = a @ c
  return ac @ ((lo + hi) / 2) + np.abs(ac) @ ((hi - lo) / 2)


def test_the_shadow_hand_merges_its_identical_columns(shadow):
  for name, n in (("index", 7), ("middle", 7), ("ring", 7), ("thumb", 9), ("little", 9)):
    s = shadow.finger(name).spec
    m = merge_parallel_tendons(s)
    assert m.coupling.shape == (s.num_coordinates, n), name
    # columns 4 and 8 of the paper's C4 (5 and 10 of C5) are the same column:
    # one virtual tendon with [0.5 + 0.5, 100 + 100] N
    k = int(np.argmax(m.f_max))
    assert (m.f_min[k], m.f_max[k]) == (1.0, 200.0), name
    assert m.coupling.dtype == s.coupling.dtype and m.actuation == s.actuation


def test_antiparallel_and_zero_columns_by_hand():
  c = np.concatenate([o.C4, -2.0 * o.C4[:, :1], np.zeros((4, 1))], axis=1)
  s = ftm_jax.FingerSpec(c, 0.5, 100.0, [0, 0, -1], np.eye(3)[[2]] * -1, [1.0], [-0.3] * 4,
                         [1.5] * 4)
  m = merge_parallel_tendons(s)
  assert m.coupling.shape == (4, 7)  # 10 columns: one antiparallel to column 0, one zero, 3 = 7
  np.testing.assert_array_equal(m.coupling[:, 0], o.C4[:, 0])
  # C_0 [0.5, 100] + (-2 C_0) [0.5, 100] = C_0 ([0.5, 100] + [-200, -1]) = C_0 [-199.5, 99]
  assert (m.f_min[0], m.f_max[0]) == (-199.5, 99.0)
  a = np.random.default_rng(0).normal(size=(500, 4))
  np.testing.assert_allclose(_support(m.coupling, m.f_min, m.f_max, a),
                             _support(c, np.full(10, 0.5), np.full(10, 100.0), a),
                             rtol=1e-12, atol=1e-12)


def test_specs_whose_tendons_stay_apart_are_returned_unchanged(shadow):
  shared = ftm_jax.FingerSpec(o.C4, 0.5, 100.0, [0, 0, -1], np.eye(3)[[2]] * -1, [1.0],
                              [-0.3] * 4, [1.5] * 4,
                              constraints=(np.array([[1, 0, 0, 0, 1, 0, 0, 0]]),
                                           np.array([100.0])))
  assert merge_parallel_tendons(shared) is shared  # its rows A f <= b are over each tendon
  torque = ftm_jax.FingerSpec(np.eye(3), -1.0, 1.0, [0, 0, -1], np.eye(3)[[2]] * -1, [1.0],
                              [-1.0] * 3, [1.0] * 3, actuation="torque")
  assert merge_parallel_tendons(torque) is torque  # no two columns of I are parallel


def _random_configurations(m, batch, seed):
  rng = np.random.default_rng(seed)
  jac = rng.normal(scale=0.05, size=(batch, 3, m))
  a = rng.normal(size=(batch, m, m))
  mass = 1e-3 * (a @ np.swapaxes(a, 1, 2) + m * np.eye(m))
  return jac, mass


@pytest.mark.parametrize("name", ["index", "thumb"])
@pytest.mark.parametrize("model", ["projection", "equilibrium"])
def test_merged_metrics_equal_the_unmerged_ones(shadow, x64, name, model):
  s = shadow.finger(name).spec
  m = merge_parallel_tendons(s)
  jac, mass = _random_configurations(s.num_coordinates, 256, seed=1)
  q = np.tile((s.q_min + s.q_max) / 2, (256, 1))
  run = jax.jit(assess_batch, static_argnames="model")
  full = run(s, jac, mass, q, model=model)
  merged = run(m, jac, mass, q, model=model)
  for field in ("peak_forces", "fi", "radius"):
    x, y = np.asarray(getattr(merged, field)), np.asarray(getattr(full, field))
    assert x.dtype == np.float64
    np.testing.assert_allclose(x, y, rtol=1e-10, atol=1e-12 * np.abs(y).max(), err_msg=field)
  assert np.array_equal(np.asarray(merged.hit), np.asarray(full.hit))
  assert np.abs(np.asarray(full.fi)).min() > 0


def test_merged_metrics_agree_in_float32(shadow):
  s = shadow.finger("thumb").spec
  m = merge_parallel_tendons(s)
  jac, mass = _random_configurations(s.num_coordinates, 256, seed=2)
  q = np.tile((s.q_min + s.q_max) / 2, (256, 1))
  run = jax.jit(assess_batch)
  full = run(s, jnp.asarray(jac, jnp.float32), jnp.asarray(mass, jnp.float32), q)
  merged = run(m, jnp.asarray(jac, jnp.float32), jnp.asarray(mass, jnp.float32), q)
  for field in ("fi", "radius"):
    x, y = np.asarray(getattr(merged, field)), np.asarray(getattr(full, field))
    assert x.dtype == np.float32
    np.testing.assert_allclose(x, y, rtol=2e-5, err_msg=field)
