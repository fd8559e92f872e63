"""Exactness of the closed-form peak forces and acceleration radius against HiGHS LPs.

1000 random configurations over five coupling shapes: the paper's 0.01*C4 (4x8) and 0.01*C5 (5x10)
with the paper's 0.5-100 N limits (the thumb's C5 torque zonotope is not centred) or random per-tendon
limits, and random positively spanning couplings (3x4, 4x6, 6x9) with random per-tendon limits (offset
torque centres). 40% of the Jacobians are near-singular (cond 1e3-1e5), 20% of the configurations carry
a joint-torque bias that may push the origin out of P, so some rays miss P (LP infeasible) and others
cross it from outside. Both force models must equal HiGHS to 1e-9 (relative) in float64 and 1e-4 in
float32 (well-conditioned J); R(P_acc) must equal the LP support oracle over all candidate facet
normals, and not exceed the HiGHS ray length in any sampled direction. The JAX side runs vmapped and
jitted once per shape and dtype (one program for both models and R); the LP side is one LP per case.
"""

from __future__ import annotations

import functools

import jax
import numpy as np

import ftm_jax
from ftm_lp_oracle import (PAPER_C4, PAPER_C5, lp_acceleration_radius, lp_peak_forces,
                           lp_ray_lengths, random_coupling, random_jacobian, random_limits,
                           random_mass, unit_vectors)

R_DIRS = 9
# (name, m, n, number of configurations)
GROUPS = (("C4", 4, 8, 250), ("C5", 5, 10, 250), ("r3x4", 3, 4, 150), ("r4x6", 4, 6, 200),
          ("r6x9", 6, 9, 150))
MODELS = ("projection", "equilibrium")
RADIUS_PER_GROUP = 60


def _config(rng, name, m, n):
  near_singular = rng.uniform() < 0.4
  jac = random_jacobian(rng, m, cond=10 ** rng.uniform(3, 5) if near_singular else None)
  if name in ("C4", "C5"):
    coupling = PAPER_C4 if name == "C4" else PAPER_C5
    if rng.uniform() < 0.5:
      f_min, f_max = np.full(n, 0.5), np.full(n, 100.0)
    else:
      f_min, f_max = rng.uniform(0.0, 5.0, n), rng.uniform(50.0, 100.0, n)
  else:
    coupling = random_coupling(rng, m, n)
    f_min, f_max = random_limits(rng, n)
  bias = rng.normal(size=m) * 0.4 if rng.uniform() < 0.2 else np.zeros(m)
  return dict(jac=jac, coupling=coupling, f_min=f_min, f_max=f_max, bias=bias,
              directions=unit_vectors(rng, R_DIRS), mass=random_mass(rng, m),
              well=not near_singular)


@functools.lru_cache(maxsize=None)
def cases():
  """Per group: stacked inputs and the HiGHS peak forces of both models (one LP per case)."""
  rng = np.random.default_rng(20240615)
  out = {}
  for name, m, n, count in GROUPS:
    cfgs = [_config(rng, name, m, n) for _ in range(count)]
    batch = {k: np.stack([c[k] for c in cfgs]) for k in cfgs[0]}
    lp = np.stack([lp_peak_forces(c["jac"], c["coupling"], c["f_min"], c["f_max"],
                                  c["directions"], model=MODELS, bias=c["bias"]) for c in cfgs])
    for i, model in enumerate(MODELS):
      batch["lp_" + model] = lp[:, i]
    out[name] = batch
  return out


@jax.jit
def _batched(jac, mass, coupling, f_min, f_max, directions, bias):
  """{model: (forces, hit)} and R(P_acc) for a batch of configurations, in one compilation."""
  def one(j, m, c, lo, hi, d, b):
    out = {mo: ftm_jax.peak_forces(j, c, lo, hi, d, model=mo, bias=b, with_hit=True)
           for mo in MODELS}
    out["radius"] = ftm_jax.acceleration_radius(j, m, c, lo, hi, bias=b)
    return out
  return jax.vmap(one)(jac, mass, coupling, f_min, f_max, directions, bias)


@functools.lru_cache(maxsize=None)
def _jax_results(name, x64, well_only):
  """The JAX side for one group (cached: each test reads the results it checks)."""
  batch = cases()[name]
  select = batch["well"] if well_only else slice(None)
  keys = ("jac", "mass", "coupling", "f_min", "f_max", "directions", "bias")
  with jax.enable_x64(x64):
    res = _batched(*(batch[k][select] for k in keys))
    out = {mo: (np.asarray(res[mo][0]), np.asarray(res[mo][1])) for mo in MODELS}
    out["radius"] = np.asarray(res["radius"])
  return out


def _check_against_lp(z, hit, lp, rtol, what):
  assert np.all(np.isfinite(z)), f"{what}: peak forces must never be NaN/inf"
  assert not np.isinf(lp).any(), f"{what}: the LP oracle found an unbounded ray: bad test data"
  crosses = np.isfinite(lp)
  # A ray that misses P (LP infeasible) is a defined fallback: force 0, hit False.
  assert not hit[~crosses].any(), f"{what}: hit must be False where the LP says the ray misses P"
  assert np.all(z[~crosses] == 0.0), what
  assert hit[crosses].all(), f"{what}: hit must be True wherever the LP finds the ray crossing P"
  rel = np.abs(z[crosses] - lp[crosses]) / lp[crosses]
  worst = int(np.argmax(rel))
  assert rel[worst] <= rtol, (f"{what}: relative error {rel[worst]:.3g} > {rtol:g}: "
                              f"ftm {z[crosses][worst]!r} vs HiGHS {lp[crosses][worst]!r}")


def test_case_mix_covers_the_required_situations():
  data = cases()
  total = sum(len(b["jac"]) for b in data.values())
  assert total >= 1000
  conds = np.concatenate([np.linalg.cond(b["jac"]) for b in data.values()])
  assert ((conds > 9e2) & (conds < 1.1e5)).sum() >= 300, "need many near-singular Jacobians"
  rows = np.concatenate([b["lp_projection"] for b in data.values()])
  assert np.isnan(rows).sum() >= 20, "some rays should miss P (origin pushed out by the bias)"
  # Origin outside P but some rays still crossing it.
  assert (np.isnan(rows).any(axis=1) & np.isfinite(rows).any(axis=1)).sum() >= 5
  # The thumb's coupling with the paper's limits: torque centre off the origin.
  c5 = data["C5"]
  centre = np.einsum("bmn,bn->bm", c5["coupling"], (c5["f_min"] + c5["f_max"]) / 2)
  assert (np.abs(centre).max(axis=1) > 0.5).sum() >= 100


def test_peak_forces_equal_highs_float64():
  for name in cases():
    batch = cases()[name]
    res = _jax_results(name, True, False)
    for model in MODELS:
      z, hit = res[model]
      assert z.dtype == np.float64
      _check_against_lp(z, hit, batch["lp_" + model], 1e-9, f"{name}/{model}")


F32_GROUPS = ("C4", "r6x9")  # each shape costs a compilation: the index finger and the largest


def test_peak_forces_equal_highs_float32():
  checked = 0
  for name in F32_GROUPS:
    batch = cases()[name]
    well = batch["well"]
    res = _jax_results(name, False, True)
    for model in MODELS:
      z, hit = res[model]
      assert z.dtype == np.float32
      _check_against_lp(z, hit, batch["lp_" + model][well], 1e-4, f"{name}/{model}")
    checked += int(well.sum())
  assert checked >= 200


@functools.lru_cache(maxsize=None)
def radius_cases():
  """LP oracle for R(P_acc) on the first RADIUS_PER_GROUP cases of each group, and HiGHS ray
  lengths in P_acc along 4 random directions."""
  rng = np.random.default_rng(7)
  out = {}
  for name, batch in cases().items():
    radii, rays = [], []
    for i in range(RADIUS_PER_GROUP):
      r, gen_map, offset = lp_acceleration_radius(batch["jac"][i], batch["mass"][i],
                                                  batch["coupling"][i], batch["f_min"][i],
                                                  batch["f_max"][i], batch["bias"][i])
      radii.append(r)
      rays.append(lp_ray_lengths(gen_map, offset, batch["f_min"][i], batch["f_max"][i],
                                 unit_vectors(rng, 4)))
    out[name] = np.asarray(radii), np.asarray(rays)
  return out


def test_acceleration_radius_equals_lp_oracle_float64():
  n_pos = 0
  for name in cases():
    ref, rays = radius_cases()[name]
    r = _jax_results(name, True, False)["radius"][:RADIUS_PER_GROUP]
    assert r.dtype == np.float64 and np.all(np.isfinite(r))
    pos = ref > 0
    n_pos += int(pos.sum())
    np.testing.assert_allclose(r[pos], ref[pos], rtol=1e-9, err_msg=name)
    # Origin outside P_acc (bias): R is clamped at exactly 0.
    np.testing.assert_array_equal(r[~pos], 0.0, err_msg=name)
    # The inscribed ball fits in every direction: R <= ray length (LP) along random directions.
    assert np.all(r[:, None] <= np.where(np.isfinite(rays), rays, np.inf) * (1 + 1e-9)), name
  assert n_pos >= 250


def test_acceleration_radius_equals_lp_oracle_float32():
  for name in F32_GROUPS:
    well = cases()[name]["well"]
    ref = radius_cases()[name][0][well[:RADIUS_PER_GROUP]]
    r = _jax_results(name, False, True)["radius"][:len(ref)]
    assert r.dtype == np.float32
    pos = ref > 0
    np.testing.assert_allclose(r[pos], ref[pos], rtol=1e-4, err_msg=name)
    assert np.all(r[~pos] == 0.0)
