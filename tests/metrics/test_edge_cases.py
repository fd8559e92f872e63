"""Singular Jacobians and biased torque sets: defined values, HiGHS agreement, no NaN (also in grads).

All programs here are the shared ones of ``ftm_programs`` (index-finger shapes: C4, m = 4, n = 8).
"""

from __future__ import annotations

import numpy as np
import pytest

import ftm_programs as programs
from ftm_jax.metrics.directions import PAPER_DIRECTIONS
from ftm_lp_oracle import (PAPER_C4, lp_acceleration_radius, lp_peak_forces, random_jacobian,
                           random_mass)

LO, HI = np.full(8, 0.5), np.full(8, 100.0)
W = np.ones(programs.R)


def _run(jac, mass, dirs, bias):
  out = programs.everything(jac, mass, PAPER_C4, LO, HI, dirs, W, bias)
  return (np.asarray(out["projection"]), np.asarray(out["projection hit"]),
          np.asarray(out["equilibrium"]), np.asarray(out["equilibrium hit"]),
          np.asarray(out["R(P_acc)"]))


def _dirs(rng, extra=()):
  """``extra`` (normalised) first, then the paper's directions, R in all."""
  d = np.concatenate([np.asarray(extra, np.float64).reshape(-1, 3), PAPER_DIRECTIONS])
  return (d / np.linalg.norm(d, axis=1, keepdims=True))[:programs.R]


def _assert_no_nan_in_gradients(jac, mass, dirs, bias):
  args = (jac, mass, PAPER_C4, LO, HI, dirs, W, bias)
  for metric, grad in programs.GRADS.items():
    for name, g in zip(("J", "M", "C", "f_min", "f_max", "bias"), grad(*args)):
      assert np.all(np.isfinite(np.asarray(g))), f"non-finite d{metric}/d{name}"


def _check_vs_lp(jac, dirs, bias, z, hit, model):
  lp = lp_peak_forces(jac, PAPER_C4, LO, HI, dirs, model=model, bias=bias)
  crosses = np.isfinite(lp)
  np.testing.assert_array_equal(hit, crosses, err_msg=f"{model}: hit vs LP feasibility")
  assert np.all(z[~crosses] == 0.0)
  np.testing.assert_allclose(z[crosses], lp[crosses], rtol=1e-9, err_msg=model)
  return crosses


def _rank_two_jacobians(rng):
  base = random_jacobian(rng, 4)
  zero_row = base.copy()
  zero_row[2] = 0.0
  dup_row = base.copy()
  dup_row[2] = dup_row[1]
  product = rng.normal(size=(3, 2)) @ rng.normal(size=(2, 4)) * 0.03  # generic rank 2
  return {"zero row": zero_row, "duplicate row": dup_row, "rank-2 product": product}


@pytest.mark.parametrize("kind", ["zero row", "duplicate row", "rank-2 product"])
def test_rank_deficient_jacobian(x64, kind):
  rng = np.random.default_rng(11)
  jac = _rank_two_jacobians(rng)[kind]
  assert np.linalg.matrix_rank(jac) == 2
  mass = random_mass(rng, 4)
  null = np.linalg.svd(jac)[0][:, 2]  # J^T null = 0: the direction the finger cannot push
  dirs = _dirs(rng, extra=[null, -null])
  zero = np.zeros(4)
  zp, hp, ze, he, r = _run(jac, mass, dirs, zero)
  for x in (zp, ze, r):
    assert np.all(np.isfinite(x))
  # P_acc is flat: R = 0 (exactly where the rank deficiency is exact in floating point).
  if kind == "rank-2 product":
    r_ref = float(_run(random_jacobian(rng, 4), mass, dirs, zero)[4])
    assert 0.0 <= float(r) <= 1e-12 * r_ref
  else:
    assert float(r) == 0.0
  # Projection model: J^+ is undefined -> every force 0 with hit False.
  assert not hp.any() and np.all(zp == 0.0)
  # Equilibrium model: finite peak forces wherever J^T d != 0 (checked against HiGHS); along the
  # null direction the set is unbounded (LP unbounded) -> 0 with hit False.
  lp = lp_peak_forces(jac, PAPER_C4, LO, HI, dirs, model="equilibrium")
  along_null = np.abs(dirs @ null) > 1 - 1e-12
  assert np.all(np.isinf(lp[along_null])) and not he[along_null].any()
  assert np.all(ze[along_null] == 0.0)
  ok = ~along_null
  assert he[ok].all()
  np.testing.assert_allclose(ze[ok], lp[ok], rtol=1e-9)
  _assert_no_nan_in_gradients(jac, mass, dirs, zero)


def _bias_pushing_origin_out(jac, factor):
  """A joint-torque bias ``J^T (s u)``: it shifts P = J^{+T} (P_tau - bias) by exactly -s u
  (J^{+T} J^T = I), with s = factor * h_P(u) for the support h_P(u) of the unbiased P along u, so
  the biased P has support (1 - factor) h_P(u) < 0 along u: the origin is outside."""
  u = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
  a = np.linalg.pinv(jac).T @ PAPER_C4
  support = u @ a @ ((LO + HI) / 2) + np.abs(u @ a * (HI - LO) / 2).sum()
  return jac.T @ (factor * support * u)


def test_origin_outside_polytope_rays_that_cross_and_rays_that_miss(x64):
  rng = np.random.default_rng(12)
  jac, mass = random_jacobian(rng, 4), random_mass(rng, 4)
  bias = _bias_pushing_origin_out(jac, 1.3)
  # Towards the centre of P the ray crosses P; away from it, it cannot (origin outside, P convex).
  centre = np.linalg.pinv(jac).T @ (PAPER_C4 @ ((LO + HI) / 2) - bias)
  dirs = _dirs(rng, extra=[centre, -centre])
  zp, hp, ze, he, r = _run(jac, mass, dirs, bias)
  crosses = _check_vs_lp(jac, dirs, bias, zp, hp, "projection")
  assert crosses[0] and not crosses[1]
  assert (~crosses).sum() >= 2
  assert np.all(zp[crosses] > 0)
  _check_vs_lp(jac, dirs, bias, ze, he, "equilibrium")
  # R(P_acc) against the LP oracle (clamped at 0 where the origin is outside P_acc).
  r_lp = lp_acceleration_radius(jac, mass, PAPER_C4, LO, HI, bias)[0]
  assert float(r) == pytest.approx(r_lp, rel=1e-9, abs=1e-12)
  _assert_no_nan_in_gradients(jac, mass, dirs, bias)


def test_huge_bias_everything_misses(x64):
  """A bias 100x the torque range: the origin is far outside P (projection, P_acc), and the
  equilibrium set {f : J^T f in P_tau - bias} is empty (P_tau - bias misses the range of J^T)."""
  rng = np.random.default_rng(13)
  jac, mass = random_jacobian(rng, 4), random_mass(rng, 4)
  bias = 100.0 * np.array([1.0, -1.0, 1.0, 1.0])
  dirs = _dirs(rng)
  zp, hp, ze, he, r = _run(jac, mass, dirs, bias)
  crosses_p = _check_vs_lp(jac, dirs, bias, zp, hp, "projection")
  crosses_e = _check_vs_lp(jac, dirs, bias, ze, he, "equilibrium")
  assert not crosses_e.any()
  assert crosses_p.sum() <= 2  # a far-away polytope subtends a small solid angle
  assert float(r) == 0.0
  _assert_no_nan_in_gradients(jac, mass, dirs, bias)


def test_assess_is_finite_at_singular_and_biased_configurations(x64):
  from ftm_jax.metrics import presets
  spec = presets.paper_finger_spec("index", -0.3 * np.ones(4), 1.5 * np.ones(4))
  rng = np.random.default_rng(14)
  jac = _rank_two_jacobians(rng)["zero row"]
  mass = random_mass(rng, 4)
  assess = programs.assess
  for bias in (np.zeros(4), _bias_pushing_origin_out(random_jacobian(rng, 4), 1.3)):
    for q in (np.zeros(4), spec.q_min, np.array([2.0, 0, 0, 0])):  # inside, at, beyond limits
      a = assess(spec, jac, mass, q, bias=bias)
      for x in a:
        assert np.all(np.isfinite(np.asarray(x)))
  a = assess(spec, jac, mass, spec.q_min, bias=np.zeros(4))
  assert float(a.jli) == 0.0 and float(a.radius) == 0.0 and float(a.score()) == 0.0
