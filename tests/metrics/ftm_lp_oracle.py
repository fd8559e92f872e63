"""Independent oracles (HiGHS LPs, numpy) and random finger data for the metric tests.

Nothing here uses ftm_jax: the LPs state the paper's definitions directly,
  projection  (eq. 14):  max z  s.t.  z d = J^{+T} (C f - bias),   f_min <= f <= f_max, z >= 0
  equilibrium:           max z  s.t.  J^T (z d) = C f - bias,      f_min <= f <= f_max, z >= 0
  support of P_acc:      max a.x  over  x = J M^{-1} (C f - bias), f_min <= f <= f_max
with J^{+T} from numpy's SVD pseudo-inverse. The directions of one configuration are independent
blocks of one LP (maximising the sum of the z_i maximises each, the blocks sharing no variable).
"""

from __future__ import annotations

import itertools

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

HIGHS = dict(primal_feasibility_tolerance=1e-10, dual_feasibility_tolerance=1e-10)

PAPER_C4 = 0.01 * np.array([
    [1, -1, 1, -1, 1, -1, 1, -1],
    [1, 1, 1, 0, -1, -1, -1, 0],
    [1, 1, 0, 0, -1, -1, 0, 0],
    [1, 0, 0, 0, -1, 0, 0, 0],
], dtype=np.float64)

PAPER_C5 = 0.01 * np.array([
    [1, -1, 1, -1, 1, 1, -1, 1, -1, 1],
    [1, 1, 1, 1, 0, -1, -1, -1, -1, 0],
    [-1, 1, -1, 0, 0, -1, 1, -1, 0, 0],
    [1, 1, 0, 0, 0, -1, -1, 0, 0, 0],
    [1, 0, 0, 0, 0, -1, 0, 0, 0, 0],
], dtype=np.float64)


# ----------------------------------------------------------------------------- random data


def orthogonal(rng, k):
  q, r = np.linalg.qr(rng.normal(size=(k, k)))
  return q * np.sign(np.diag(r))


def random_jacobian(rng, m, cond=None, scale=0.05):
  """(3, m) J = U diag(s) V with singular values scale*[1, u, 1/cond]; cond None: at most ~3."""
  if cond is None:
    s = scale * rng.uniform(0.3, 1.0, 3)
  else:
    s = scale * np.array([1.0, rng.uniform(0.3, 1.0), 1.0 / cond])
  return orthogonal(rng, 3) @ np.diag(s) @ orthogonal(rng, m)[:3]


def random_mass(rng, m, scale=1e-4):
  """SPD (m, m) mass matrix with condition number at most ~20."""
  b = rng.normal(size=(m, m))
  return scale * (b @ b.T / m + 0.2 * np.eye(m))


def random_coupling(rng, m, n, arm=0.01):
  """(m, n) moment arms whose columns positively span R^m: C lam = 0 for lam > 0, rank m."""
  while True:
    c0 = rng.normal(size=(m, n - 1))
    lam = rng.uniform(0.5, 2.0, n)
    c = np.concatenate([c0, -(c0 @ lam[:-1])[:, None] / lam[-1]], axis=1)
    if np.linalg.svd(c, compute_uv=False)[-1] > 0.1:
      return arm * c[:, rng.permutation(n)]


def random_limits(rng, n):
  """Per-tendon limits with 10*lam in (f_min, f_max) for any lam in [0.5, 2] (origin inside P_tau)."""
  return rng.uniform(0.0, 5.0, n), rng.uniform(20.0, 100.0, n)


def unit_vectors(rng, r):
  d = rng.normal(size=(r, 3))
  return d / np.linalg.norm(d, axis=1, keepdims=True)


# ----------------------------------------------------------------------------- LP oracles


def _ray_block_lp(maps, rhs, f_min, f_max):
  """max sum z_i s.t. maps[i] [z_i; f_i] = rhs[i], f_min <= f_i <= f_max, z_i >= 0.

  Returns z (r,). Falls back to one LP per block if the joint LP is not optimal, so a block that is
  infeasible (the ray misses P) gives nan and one that is unbounded gives inf.
  """
  return ray_block_lp(maps, rhs, [(0.0, None)] + list(zip(f_min, f_max)))


def ray_block_lp(maps, rhs, bounds):
  """max sum z_i s.t. maps[i] x_i = rhs[i], x_i within ``bounds`` (one (lo, hi) per column of a
  block, shared by the blocks; None: unbounded), z_i = x_i[0].

  Returns z (r,): the blocks share no variable, so maximising the sum maximises each. If the joint
  LP is not optimal, one LP per block: nan where a block is infeasible, inf where it is unbounded.
  """
  r = len(maps)
  nv = maps[0].shape[1]
  assert len(bounds) == nv
  a_eq = sp.block_diag(maps, format="csr")
  cost = np.zeros(r * nv)
  cost[::nv] = -1.0
  bounds = list(bounds) * r
  res = linprog(cost, A_eq=a_eq, b_eq=np.concatenate(rhs), bounds=bounds, method="highs",
                options=HIGHS)
  if res.status == 0:
    return res.x[::nv].copy()
  out = np.empty(r)
  for i in range(r):
    res = linprog(cost[:nv], A_eq=maps[i], b_eq=rhs[i], bounds=bounds[:nv], method="highs",
                  options=HIGHS)
    if res.status not in (0, 3):  # infeasible, or stopped on numerical difficulties
      res = _recheck(cost[:nv], maps[i], rhs[i], bounds[:nv])
    out[i] = res.x[0] if res.status == 0 else (np.inf if res.status == 3 else np.nan)
  return out


def _recheck(cost, a_eq, b_eq, bounds):
  """A block HiGHS does not solve at the tight tolerances (infeasible, or stopped on numerical
  difficulties), solved again at HiGHS's defaults: an optimum whose point meets the equalities to
  1e-9 of their scale and the bounds exactly is taken; otherwise the block counts as infeasible.
  (On an ill-conditioned block, cond(J) ~ 1e5, the tight run can stop with "numerical
  difficulties" on a block that has a solution: seen once, on an AMD EPYC host, for a block that
  solves at the defaults with a residual of 5e-10.)"""
  res = linprog(cost, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method="highs")
  if res.status != 0:
    return res
  x = res.x
  scale = max(1.0, float(np.abs(a_eq).max() * np.abs(x).max()), float(np.abs(b_eq).max()))
  lo = np.array([-np.inf if b[0] is None else b[0] for b in bounds])
  hi = np.array([np.inf if b[1] is None else b[1] for b in bounds])
  if np.abs(a_eq @ x - b_eq).max() <= 1e-9 * scale and np.all(x >= lo) and np.all(x <= hi):
    return res
  res.status = 2
  return res


def _peak_force_blocks(jac, coupling, directions, model, bias):
  maps, rhs = [], []
  if model == "projection":
    a = np.linalg.pinv(jac).T  # (3, m), from the SVD
    for d in directions:
      maps.append(np.concatenate([d[:, None], -a @ coupling], axis=1))
      rhs.append(-a @ bias)
  elif model == "equilibrium":
    for d in directions:
      maps.append(np.concatenate([(jac.T @ d)[:, None], -coupling], axis=1))
      rhs.append(-bias)
  else:
    raise ValueError(model)
  return maps, rhs


def lp_peak_forces(jac, coupling, f_min, f_max, directions, model="projection", bias=None):
  """HiGHS peak forces along each direction; nan where the ray misses P, inf where unbounded.

  ``model`` may be a tuple of models: then one LP holds the blocks of all of them and the result
  is (len(model), r).
  """
  bias = np.zeros(coupling.shape[0]) if bias is None else np.asarray(bias)
  models = (model,) if isinstance(model, str) else tuple(model)
  maps, rhs = [], []
  for mo in models:
    mp, rh = _peak_force_blocks(jac, coupling, directions, mo, bias)
    maps += mp
    rhs += rh
  z = _ray_block_lp(maps, rhs, f_min, f_max).reshape(len(models), len(directions))
  return z[0] if isinstance(model, str) else z


def lp_ray_lengths(gen_map, offset, f_min, f_max, directions):
  """HiGHS ray lengths from the origin in {gen_map f + offset : f in box} along each direction."""
  maps = [np.concatenate([d[:, None], -gen_map], axis=1) for d in directions]
  return _ray_block_lp(maps, [offset] * len(maps), f_min, f_max)


def lp_support(gen_map, offset, f_min, f_max, normals):
  """HiGHS support values max_{f in box} a.(gen_map f + offset) for each row a of normals."""
  k, n = len(normals), gen_map.shape[1]
  cost = -(normals @ gen_map).ravel()
  res = linprog(cost, bounds=list(zip(f_min, f_max)) * k, method="highs", options=HIGHS)
  assert res.status == 0, res.message
  f = res.x.reshape(k, n)
  return np.einsum("kd,kd->k", normals, f @ gen_map.T) + normals @ offset


def pair_normals(gens, rtol=1e-10):
  """Unit cross products of all non-parallel pairs of the columns of gens (3, n), both signs."""
  out = []
  for i, j in itertools.combinations(range(gens.shape[1]), 2):
    a = np.cross(gens[:, i], gens[:, j])
    if np.linalg.norm(a) > rtol * np.linalg.norm(gens[:, i]) * np.linalg.norm(gens[:, j]):
      out.append(a / np.linalg.norm(a))
  out = np.asarray(out)
  return np.concatenate([out, -out], axis=0)


def lp_acceleration_radius(jac, mass, coupling, f_min, f_max, bias=None):
  """min over candidate facet normals a of the HiGHS support value h(a) of P_acc, clamped at 0."""
  m = coupling.shape[0]
  bias = np.zeros(m) if bias is None else np.asarray(bias)
  jm = np.linalg.solve(mass, jac.T).T  # J M^{-1}
  gen_map = jm @ coupling
  gens = gen_map * ((f_max - f_min) / 2)[None, :]
  normals = pair_normals(gens)
  h = lp_support(gen_map, -jm @ bias, f_min, f_max, normals)
  return max(0.0, float(h.min())), gen_map, -jm @ bias
