"""Agreement with pycapacity (Skuric et al., JOSS 2023), an independent implementation.

* ``acceleration_radius`` equals the inscribed radius ``min_k b_k / |a_k|`` of the H-representation
  of ``pycapacity.human.acceleration_polytope(J, N, M, F_min, F_max)``.
* The ``equilibrium`` peak forces lie between the ray lengths in pycapacity's iterative (inner)
  ``human.force_polytope`` and in that polytope grown by its tolerance.
"""

from __future__ import annotations

import numpy as np
import pytest
from pycapacity.human import acceleration_polytope, force_polytope

import ftm_programs as programs
from ftm_lp_oracle import PAPER_C4, random_coupling, random_jacobian, random_mass, unit_vectors

W = np.ones(programs.R)


def _unit_hrep(poly):
  h, d = np.asarray(poly.H, np.float64), np.asarray(poly.d, np.float64).ravel()
  norm = np.linalg.norm(h, axis=1)
  return h / norm[:, None], d / norm


def _ray(h, d, u):
  """Ray length from the origin along u in {x : h x <= d} (origin inside)."""
  hu = h @ u
  ahead = hu > 1e-12
  return np.min(d[ahead] / hu[ahead])


def _couplings(rng):
  """Index-finger shapes (the shared compiled programs): the paper's C4 and a random 4x8."""
  return [("C4", PAPER_C4), ("random 4x8", random_coupling(rng, 4, 8))]


@pytest.mark.parametrize("index", [0, 1])
def test_acceleration_radius_equals_pycapacity_inscribed_radius(x64, index):
  rng = np.random.default_rng(100 + index)
  name, c = _couplings(rng)[index]
  m, n = c.shape
  for trial in range(3):
    jac = random_jacobian(rng, m, cond=None if trial < 2 else 1e3)
    mass = random_mass(rng, m)
    lo = np.full(n, 0.5) if trial == 0 else rng.uniform(0, 5, n)
    hi = np.full(n, 100.0) if trial == 0 else rng.uniform(20, 100, n)
    h, d = _unit_hrep(acceleration_polytope(jac, c, mass, lo, hi))
    want = max(0.0, d.min())
    dirs = unit_vectors(rng, programs.R)
    got = float(programs.everything(jac, mass, c, lo, hi, dirs, W, np.zeros(m))["R(P_acc)"])
    assert want > 0
    assert got == pytest.approx(want, rel=1e-9), (name, trial)


@pytest.mark.parametrize("index", [0, 1])
def test_equilibrium_peak_forces_bracketed_by_pycapacity_force_polytope(x64, index):
  rng = np.random.default_rng(200 + index)
  name, c = _couplings(rng)[index]
  m, n = c.shape
  tol = 1e-3
  for trial in range(2):
    jac = random_jacobian(rng, m)
    lo, hi = np.full(n, 0.5), np.full(n, 100.0)
    bias = np.zeros(m) if trial == 0 else 0.05 * rng.normal(size=m)
    dirs = unit_vectors(rng, programs.R)
    # ftm_jax: J^T f = C f - bias. pycapacity 2.1.9's docstring says J^T f = N F + torque_bias but
    # its code (x_bias = -pinv(J^T) bias) computes J^T f = N F - torque_bias.
    h, d = _unit_hrep(force_polytope(jac, c, lo, hi, tol, torque_bias=bias))
    assert d.min() > 0, "test data: the origin should be inside"
    inner = np.array([_ray(h, d, u) for u in dirs])
    outer = np.array([_ray(h, d + tol, u) for u in dirs])
    out = programs.everything(jac, random_mass(rng, m), c, lo, hi, dirs, W, bias)
    z = np.asarray(out["equilibrium"])
    assert np.asarray(out["equilibrium hit"]).all()
    assert np.all(inner <= z * (1 + 1e-9)), (name, trial, inner - z)
    assert np.all(z <= outer * (1 + 1e-9)), (name, trial, z - outer)
