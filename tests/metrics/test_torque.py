"""Torque-driven fingers (paper Sec. VI): C = I and bilateral joint-torque limits, against HiGHS LPs.

A torque-driven finger is the tendon model with the identity as coupling and joint torques (N m, which
may be negative) as the "tendon forces": ``P_tau = [tau_min, tau_max]^m``, a box. 240 random cases in
float64: m = 4 and 5 (120 each; the Shadow fingers' sizes), asymmetric limits around 0 (``tau_min in -[0.05, 3]``,
``tau_max in [0.05, 3]`` N m), 30 % near-singular Jacobians (cond 1e3-1e5), 20 % with a joint-torque
bias (gravity) that may push the origin out of P (rays then miss it: force 0, hit False). Peak forces of
both models (projection, eq. 14; equilibrium) and the acceleration radius (eq. 20) must equal the LP
oracles of ``ftm_lp_oracle`` to 1e-9 relative, as for the tendon-driven fingers.
"""

from __future__ import annotations

import functools

import jax
import numpy as np
import pytest

import ftm_jax
from ftm_jax import FingerSpec
from ftm_jax.errors import FtmError
from ftm_jax.metrics.directions import PAPER_DIRECTIONS, PAPER_WEIGHTS
from ftm_lp_oracle import (lp_acceleration_radius, lp_peak_forces, lp_ray_lengths, random_jacobian,
                           random_mass, unit_vectors)

DIMS = (4, 5)
PER_DIM = 120
MODELS = ("projection", "equilibrium")
R_DIRS = 9


def _case(rng, m):
  near_singular = rng.uniform() < 0.3
  jac = random_jacobian(rng, m, cond=10 ** rng.uniform(3, 5) if near_singular else None)
  lo, hi = -rng.uniform(0.05, 3.0, m), rng.uniform(0.05, 3.0, m)
  bias = rng.normal(size=m) * 0.5 if rng.uniform() < 0.2 else np.zeros(m)
  return dict(jac=jac, coupling=np.eye(m), f_min=lo, f_max=hi, bias=bias,
              directions=unit_vectors(rng, R_DIRS), mass=random_mass(rng, m))


@functools.lru_cache(maxsize=None)
def cases():
  """Per m: stacked inputs and the HiGHS results (peak forces of both models, radius, 4 rays)."""
  rng = np.random.default_rng(20240616)
  out = {}
  for m in DIMS:
    cfgs = [_case(rng, m) for _ in range(PER_DIM)]
    batch = {k: np.stack([c[k] for c in cfgs]) for k in cfgs[0]}
    lp = np.stack([lp_peak_forces(c["jac"], c["coupling"], c["f_min"], c["f_max"], c["directions"],
                                  model=MODELS, bias=c["bias"]) for c in cfgs])
    for i, model in enumerate(MODELS):
      batch["lp_" + model] = lp[:, i]
    radii, rays = [], []
    for c in cfgs:
      r, gen_map, offset = lp_acceleration_radius(c["jac"], c["mass"], c["coupling"], c["f_min"],
                                                  c["f_max"], c["bias"])
      radii.append(r)
      rays.append(lp_ray_lengths(gen_map, offset, c["f_min"], c["f_max"], unit_vectors(rng, 4)))
    batch["lp_radius"], batch["lp_rays"] = np.asarray(radii), np.asarray(rays)
    out[m] = batch
  return out


@jax.jit
def _batched(jac, coupling, f_min, f_max, directions, bias, mass):
  def one(j, c, lo, hi, d, b, mm):
    forces = {mo: ftm_jax.peak_forces(j, c, lo, hi, d, model=mo, bias=b, with_hit=True)
              for mo in MODELS}
    return forces, ftm_jax.acceleration_radius(j, mm, c, lo, hi, bias=b)
  return jax.vmap(one)(jac, coupling, f_min, f_max, directions, bias, mass)


def test_case_mix_covers_the_required_situations():
  data = cases()
  assert sum(len(b["jac"]) for b in data.values()) >= 200
  lo = np.concatenate([b["f_min"] for b in data.values()], axis=None)
  assert (lo < 0).all(), "torque limits are bilateral"
  rows = np.concatenate([b["lp_projection"] for b in data.values()])
  assert np.isnan(rows).sum() >= 10, "some rays should miss P (origin pushed out by the bias)"
  conds = np.concatenate([np.linalg.cond(b["jac"]) for b in data.values()])
  assert (conds > 9e2).sum() >= 50


def test_torque_driven_metrics_equal_highs_float64(x64):
  n_force, n_radius = 0, 0
  for m, b in cases().items():
    keys = ("jac", "coupling", "f_min", "f_max", "directions", "bias", "mass")
    forces, radius = _batched(*(b[k] for k in keys))
    for model in MODELS:
      z, hit = (np.asarray(x) for x in forces[model])
      lp = b["lp_" + model]
      what = f"m={m}/{model}"
      assert z.dtype == np.float64 and np.all(np.isfinite(z)), what
      assert not np.isinf(lp).any(), f"{what}: unbounded LP ray: bad test data"
      crosses = np.isfinite(lp)
      assert not hit[~crosses].any() and np.all(z[~crosses] == 0.0), what
      assert hit[crosses].all(), what
      # 1e-9 relative, plus an absolute floor of 1e-15 cond(J) times the case's largest force: a
      # near-singular J with a bias that puts the origin near the boundary of P gives forces of a few
      # 0.01 N beside 100 N ones, whose rounding error (both sides) is ~cond(J) eps * 100 N
      floor = 1e-15 * np.linalg.cond(b["jac"])[:, None] * np.nanmax(lp, axis=1, initial=0)[:, None]
      err = np.abs(z - np.where(crosses, lp, 0.0))
      bad = crosses & (err > 1e-9 * np.abs(np.where(crosses, lp, 0.0)) + floor)
      assert not bad.any(), f"{what}: {z[bad]} vs HiGHS {lp[bad]}"
      n_force += int(crosses.sum())
    r = np.asarray(radius)
    ref = b["lp_radius"]
    pos = ref > 0
    np.testing.assert_allclose(r[pos], ref[pos], rtol=1e-9, err_msg=f"m={m}/radius")
    np.testing.assert_array_equal(r[~pos], 0.0)
    rays = b["lp_rays"]
    assert np.all(r[:, None] <= np.where(np.isfinite(rays), rays, np.inf) * (1 + 1e-9))
    n_radius += int(pos.sum())
  assert n_force >= 2 * 200 * R_DIRS * 0.9 and n_radius >= 180


def test_torque_spec_accepts_bilateral_limits_and_a_box(x64):
  """FingerSpec(actuation='torque'): C = I with negative lower limits is valid (a tendon finger with the
  same numbers is not), and FI through the spec equals the weighted mean of the LP peak forces."""
  b = cases()[4]
  spec = FingerSpec(np.eye(4), b["f_min"][0], b["f_max"][0], [0, 0, -1], PAPER_DIRECTIONS,
                    PAPER_WEIGHTS, -np.ones(4), np.ones(4), actuation="torque")
  with pytest.raises(FtmError):
    FingerSpec(np.eye(4), b["f_min"][0], b["f_max"][0], [0, 0, -1], PAPER_DIRECTIONS,
               PAPER_WEIGHTS, -np.ones(4), np.ones(4), actuation="tendon")
  ok = [i for i in range(PER_DIM) if not b["bias"][i].any()][:20]
  fi = jax.jit(jax.vmap(lambda j: ftm_jax.force_index(j, spec.coupling, spec.f_min, spec.f_max,
                                                       spec.directions, spec.weights)))
  got = np.asarray(fi(b["jac"][ok]))
  ref = [np.sum(PAPER_WEIGHTS * lp_peak_forces(b["jac"][i], np.eye(4), spec.f_min, spec.f_max,
                                                 spec.directions)) / PAPER_WEIGHTS.sum() for i in ok]
  np.testing.assert_allclose(got, ref, rtol=1e-9)
