"""Bounds of FI and R(P_acc) from a few facets (ftm_jax.metrics.bounds): ``exact`` is the metric
front's values, the bounds are never below them for any choice of pairs (float32 and float64), and
the pair ``exact`` reports as binding reproduces each metric on its own."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ftm_jax.geometry import zonotope as zt
from ftm_jax.metrics import assess_batch, bounds
from ftm_jax.metrics.spec import merge_parallel_tendons


def _configs(spec, b, dtype, seed=0):
  """Random Jacobians (3, k, B) and SPD mass matrices (k, k, B) of a finger's size."""
  rng = np.random.default_rng(seed)
  k = spec.num_coordinates
  jac = 0.05 * rng.normal(size=(b, 3, k))
  a = rng.normal(size=(b, k, k))
  mass = 1e-4 * (a @ np.swapaxes(a, 1, 2) + 0.5 * np.eye(k))
  q = rng.uniform(spec.q_min, spec.q_max, size=(b, spec.num_joints))
  return (jnp.asarray(jac, dtype), jnp.asarray(mass, dtype), jnp.asarray(q, dtype))


def _trailing(x):
  return jnp.moveaxis(x, 0, -1)


@pytest.mark.parametrize("finger", ["thumb", "index"])
def test_exact_is_the_metric_front(shadow, finger):
  spec = merge_parallel_tendons(shadow.finger(finger).spec)
  jac, mass, q = _configs(spec, 256, jnp.float32)
  ex = jax.jit(lambda j, m: bounds.exact(bounds.prepare(spec, _trailing(j), _trailing(m)),
                                         spec.weights))(jac, mass)
  a = jax.jit(lambda j, m, q: assess_batch(spec, j, m, q))(jac, mass, q)
  np.testing.assert_allclose(ex.peak_forces.T, a.peak_forces, rtol=1e-6, atol=1e-6)
  np.testing.assert_array_equal(ex.hit.T, a.hit)
  np.testing.assert_allclose(ex.fi, a.fi, rtol=1e-6)
  np.testing.assert_allclose(ex.radius, a.radius, rtol=1e-6)


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_bounds_are_never_below_the_exact_metrics(shadow, dtype, x64):
  rng = np.random.default_rng(1)
  for finger in ("thumb", "middle"):
    spec = merge_parallel_tendons(shadow.finger(finger).spec)
    jac, mass, _ = _configs(spec, 2048, dtype, seed=2)
    prep = jax.jit(lambda j, m: bounds.prepare(spec, _trailing(j), _trailing(m)))(jac, mass)
    ex = jax.jit(lambda p: bounds.exact(p, spec.weights))(prep)
    table = bounds.pairs(spec.num_tendons)
    ub = jax.jit(lambda p, f, a: bounds.upper_bounds(p, spec.weights, f, a))
    for k_f, k_a in ((1, 1), (6, 4), (len(table), len(table))):
      fi_ub, r_ub = ub(prep, table[rng.choice(len(table), k_f, replace=False)],
                       table[rng.choice(len(table), k_a, replace=False)])
      assert (np.asarray(fi_ub) >= np.asarray(ex.fi)).all(), (finger, k_f)
      assert (np.asarray(r_ub) >= np.asarray(ex.radius)).all(), (finger, k_a)
    # every pair: R's bound is R plus at most the rounding allowance, where the bounds' stricter
    # validity test (margin 100) keeps the same facets as the exact path's
    same = np.all(np.asarray(zt.pair_facets(prep.acc, table).valid)
                  == np.asarray(zt.pair_facets(prep.acc, table, margin=1.0).valid), axis=0)
    assert same.mean() > 0.5
    excess = np.asarray(r_ub) - np.asarray(ex.radius)
    allowed = np.asarray(bounds.slack(prep.acc)) + 8 * np.finfo(dtype).eps * np.asarray(ex.radius)
    assert (excess[same] <= allowed[same]).all(), finger


def test_the_binding_pair_alone_gives_each_metric(shadow):
  spec = merge_parallel_tendons(shadow.finger("thumb").spec)
  jac, mass, _ = _configs(spec, 512, jnp.float32)
  table = jnp.asarray(bounds.pairs(spec.num_tendons))

  def one_pair(z, pair):  # the rows of one generator pair of an unbatched zonotope
    return zt.pair_facets(z, pair[None], margin=1.0)

  @jax.jit
  def run(jac, mass):
    prep = bounds.prepare(spec, _trailing(jac), _trailing(mass))
    ex = bounds.exact(prep, spec.weights)
    per = lambda x: jnp.moveaxis(x, -1, 0)  # configurations first, for vmap
    r = jax.vmap(lambda z, k: zt.radius_upper_bound(one_pair(z, table[k])))(
        jax.tree.map(per, prep.acc), ex.acc_pair)
    rays = lambda z, d, k: zt.ray_upper_bounds(one_pair(z, table[k]), d[None],
                                               min_cosine=1e-12)[0]
    z = jax.vmap(jax.vmap(rays, in_axes=(None, 0, 0)))(
        jax.tree.map(per, prep.force.zonotope), per(prep.force.rays), ex.force_pair.T)
    return ex, r, z.T

  ex, r, z = run(jac, mass)
  np.testing.assert_allclose(r, ex.radius, rtol=1e-5)
  hit = np.asarray(ex.hit)
  assert hit.mean() > 0.9
  np.testing.assert_allclose(np.asarray(z)[hit], np.asarray(ex.peak_forces)[hit], rtol=1e-5,
                             atol=1e-5)


def test_exact_without_binding_has_the_same_metrics(shadow):
  spec = merge_parallel_tendons(shadow.finger("index").spec)
  jac, mass, _ = _configs(spec, 64, jnp.float32)
  prep = bounds.prepare(spec, _trailing(jac), _trailing(mass))
  a = jax.jit(lambda p: bounds.exact(p, spec.weights))(prep)
  b = jax.jit(lambda p: bounds.exact(p, spec.weights, binding=False))(prep)
  for x, y in zip(a[:4], b[:4]):
    np.testing.assert_array_equal(x, y)
  assert not np.asarray(b.force_pair).any() and not np.asarray(b.acc_pair).any()


def test_applies_only_to_box_limits_and_the_projection_model(shadow):
  spec = shadow.finger("index").spec
  assert bounds.applies(spec, "projection")
  assert not bounds.applies(spec, "equilibrium")
  assert not bounds.applies(spec.replace(validate=False, actuation="mjcf"), "projection")
