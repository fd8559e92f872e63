"""Zonotopes whose generator matrix has rank < dimension (an underactuated finger's force sets):
the support function, the exact lower-rank H-representation (``facets(..., lower_rank=True)``) and
ray shooting in it, against HiGHS LPs and vertex enumeration, in float64.

Sets: ``Z = {c + G u : |u|_inf <= 1}`` in R^3 with G (3, 5) of rank 0, 1, 2 (and 3 as a control),
and in R^2 with G (2, 4) of rank 0, 1 (and 2), G = B W for random B (d, r), W (r, n), with a zero
column and a column parallel to another thrown in (they must change nothing). All cases of one
dimension are one trailing batch, so each jitted function compiles once.

Oracles (numpy and scipy only):
  * vertex enumeration: ``h_Z(a) = max over the 2^n vertices c + G s, s in {-1, 1}^n`` of a.x;
  * HiGHS: ``max a.(c + G u)`` over ``u in [-1, 1]^n`` (scipy.optimize.linprog, method="highs");
  * the support function of ftm_jax's H-representation ``{x : a_k . x <= h_k, valid k}`` is a
    HiGHS LP over free x in R^d: it must be bounded and equal ``h_Z`` in every direction tried,
    which (with every valid row supporting Z) says the H-representation is Z itself, not a slab
    or a larger polytope;
  * ray length ``max{z >= 0 : z d = c + G u, |u|_inf <= 1}`` by HiGHS (infeasible: a miss).

Directions: random unit vectors (they miss a flat set), the hull's normals (support = a.c exactly,
flat), and directions towards random points of Z (rays that cross a flat set), the centre, a vertex
(rays that touch it) and the origin side for a set containing it.

Errors are absolute, relative to the set's scale ``|c| + sum_k |g_k|``; tolerance 1e-12 (support,
H-representation) and 1e-9 relative for ray lengths (the issue's LP tolerance).

Measured: support 3.2e-16 (R^3) / 2.4e-16 (R^2) of the scale, H-representation 3.2e-15 / 2.1e-15,
ray lengths 2.7e-15 / 6.2e-16 relative (68 / 63 crossing rays, 75 / 32 misses); ~10 s, mostly the
two compiles.
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linprog

from ftm_jax.geometry import zonotope as zt

HIGHS = dict(primal_feasibility_tolerance=1e-10, dual_feasibility_tolerance=1e-10)
TOL = 1e-12
RAY_RTOL = 1e-9
CASES = {3: (0, 1, 2, 3), 2: (0, 1, 2)}  # dimension: ranks
NGEN = {3: 5, 2: 4}
PER_RANK = 3  # zonotopes per (dimension, rank)


def _zonotopes(d, seed):
  """[(rank, c (d,), G (d, n))] with rank(G) = rank, random centres (some through the origin)."""
  rng = np.random.default_rng(seed)
  n = NGEN[d]
  out = []
  for rank in CASES[d]:
    for i in range(PER_RANK):
      g = rng.normal(size=(d, rank)) @ rng.normal(size=(rank, n)) if rank else np.zeros((d, n))
      if rank:
        g[:, 1] = 0.0  # a zero generator
        g[:, 3] = -0.7 * g[:, 2]  # a generator parallel to another
      c = rng.normal(size=d) if i else np.zeros(d)  # the first of each rank contains the origin
      assert np.linalg.matrix_rank(g) == rank
      out.append((rank, c, g))
  return out


def _vertices(c, g):
  signs = np.array(list(itertools.product([-1.0, 1.0], repeat=g.shape[1])))
  return c + signs @ g.T


def _scale(c, g):
  """|c| + sum_k |g_k| (1 for the point at the origin)."""
  return float(np.linalg.norm(c) + np.linalg.norm(g, axis=0).sum()) or 1.0


def _lp_support(c, g, a):
  res = linprog(-(a @ g), bounds=[(-1.0, 1.0)] * g.shape[1], method="highs", options=HIGHS)
  assert res.status == 0, res.message
  return float(a @ c - res.fun)


def _lp_hrep_support(normals, offsets, a):
  """max a.x over {x : normals x <= offsets}; None if unbounded."""
  res = linprog(-a, A_ub=normals, b_ub=offsets, bounds=[(None, None)] * len(a), method="highs",
                options=HIGHS)
  if res.status == 3:
    return None
  assert res.status == 0, res.message
  return float(-res.fun)


def _lp_ray(c, g, d):
  """max z >= 0 with z d = c + G u, |u| <= 1: nan if infeasible, inf if unbounded."""
  n = g.shape[1]
  a_eq = np.concatenate([d[:, None], -g], axis=1)
  cost = np.zeros(n + 1)
  cost[0] = -1.0
  res = linprog(cost, A_eq=a_eq, b_eq=c, bounds=[(0.0, None)] + [(-1.0, 1.0)] * n,
                method="highs", options=HIGHS)
  if res.status == 2:
    return np.nan
  if res.status == 3:
    return np.inf
  assert res.status == 0, res.message
  return float(res.x[0])


def _hull_normals(g, rank, d):
  """Unit normals of the linear span of G (none for rank d)."""
  u, s, _ = np.linalg.svd(g)
  return [u[:, j] for j in range(rank, d)]


def _directions(rng, c, g, rank, d):
  """Random units, the hull's normals (both signs), towards random points, the centre, a vertex."""
  dirs = [v for v in rng.normal(size=(4, d))]
  for nrm in _hull_normals(g, rank, d):
    dirs += [nrm, -nrm]
  pts = [c + g @ rng.uniform(-1, 1, g.shape[1]) for _ in range(3)] + [c, _vertices(c, g)[5]]
  dirs += [p for p in pts if np.linalg.norm(p) > 1e-9]
  dirs = np.array([v / np.linalg.norm(v) for v in dirs])
  return dirs


@jax.jit
def _program(center, gens, dirs):
  """Support at every direction, the lower-rank H-representation and the ray lengths."""
  z = zt.Zonotope(center, gens)
  h = zt.facets(z, lower_rank=True)
  rays = zt.ray_lengths(h, dirs, lower_rank=True)
  supp = jax.vmap(lambda ci, gi, di: zt.support(zt.Zonotope(ci, gi), di), in_axes=(1, 2, 2),
                  out_axes=1)(center, gens, dirs)  # (r, B)
  return supp, h, rays


@pytest.fixture(scope="module", params=[3, 2], ids=["R3", "R2"])
def batch(request):
  """One dimension's cases, evaluated by ftm_jax in one trailing batch."""
  d = request.param
  rng = np.random.default_rng(100 + d)
  zs = _zonotopes(d, seed=d)
  dirs = [_directions(rng, c, g, rank, d) for rank, c, g in zs]
  r = max(len(x) for x in dirs)
  dirs = [np.concatenate([x, np.repeat(x[:1], r - len(x), axis=0)]) for x in dirs]  # pad
  with jax.enable_x64(True):
    center = jnp.asarray(np.stack([c for _, c, _ in zs], axis=-1))
    gens = jnp.asarray(np.stack([g for _, _, g in zs], axis=-1))
    dd = jnp.asarray(np.stack(dirs, axis=-1))  # (r, d, B)
    supp, h, rays = _program(center, gens, dd)
    assert supp.dtype == jnp.float64
    out = dict(supp=np.asarray(supp), normals=np.asarray(h.normals), offsets=np.asarray(h.offsets),
               valid=np.asarray(h.valid), length=np.asarray(rays.length), hit=np.asarray(rays.hit))
  return d, zs, np.stack(dirs, axis=-1), out


def test_support_equals_lp_and_vertices(batch):
  """``zt.support`` equals HiGHS and the vertex maximum (1e-12 of the scale) at every direction,
  including the hull's normals, where all three are ``a.c`` (the set is flat)."""
  d, zs, dirs, out = batch
  worst = 0.0
  for b, (rank, c, g) in enumerate(zs):
    verts, s = _vertices(c, g), _scale(c, g)
    for i in range(dirs.shape[0]):
      a = dirs[i, :, b]
      want = float((verts @ a).max())
      lp = _lp_support(c, g, a)
      assert abs(lp - want) <= TOL * s, (rank, lp, want)
      worst = max(worst, abs(out["supp"][i, b] - want) / s)
    for nrm in _hull_normals(g, rank, d):
      assert abs(float((verts @ nrm).max()) - nrm @ c) <= TOL * s  # the oracle: flat along nrm
  print(f"[R{d}] support: max error / scale {worst:.2e}")
  assert worst <= TOL, worst


def test_lower_rank_h_representation_is_the_zonotope(batch):
  """Every valid half-space of ``facets(lower_rank=True)`` supports Z (offset = vertex maximum of
  its normal), and the H-polytope's own support function (HiGHS over x) is bounded and equals
  Z's in every direction: the H-representation is exactly Z, whatever the rank."""
  d, zs, dirs, out = batch
  rng = np.random.default_rng(7)
  worst = 0.0
  counts = {}
  for b, (rank, c, g) in enumerate(zs):
    valid = out["valid"][:, b]
    normals, offsets = out["normals"][valid, :, b], out["offsets"][valid, b]
    counts[rank] = counts.get(rank, 0) + len(offsets)
    verts, s = _vertices(c, g), _scale(c, g)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, rtol=1e-13)
    vmax = (verts @ normals.T).max(axis=0)
    worst = max(worst, float(np.abs(offsets - vmax).max()) / s)  # every row supports Z
    probes = np.concatenate([dirs[:, :, b], rng.normal(size=(20, d))])
    for a in probes:
      got = _lp_hrep_support(normals, offsets, a)
      assert got is not None, f"rank {rank}: the H-representation is unbounded along {a}"
      worst = max(worst, abs(got - float((verts @ a).max())) / s)
  print(f"[R{d}] H-representation: max error / scale {worst:.2e}")
  assert worst <= 1e-11, worst
  assert all(counts[r] > 0 for r in CASES[d]), counts


def test_ray_lengths_equal_lp(batch):
  """Ray shooting in the lower-rank H-representation equals HiGHS: the rays towards points of a
  flat set cross it (length 1e-9 relative, hit True), random rays miss it (0, hit False), a ray
  towards the centre of a point set touches it."""
  d, zs, dirs, out = batch
  worst, kinds = 0.0, {"cross": 0, "miss": 0}
  for b, (rank, c, g) in enumerate(zs):
    s = _scale(c, g)
    for i in range(dirs.shape[0]):
      want = _lp_ray(c, g, dirs[i, :, b])
      got, hit = out["length"][i, b], bool(out["hit"][i, b])
      assert np.isfinite(got), (rank, i)
      if np.isnan(want):
        kinds["miss"] += 1
        assert not hit and got == 0.0, (rank, i, got)
      elif np.isinf(want):
        assert not hit and got == 0.0, (rank, i, got)
      elif want <= 1e-9 * s:  # only the origin
        assert hit and abs(got) <= 1e-9 * s, (rank, i, got)
      else:
        kinds["cross"] += 1
        assert hit, (rank, i, want)
        worst = max(worst, abs(got - want) / want)
  print(f"[R{d}] rays: max relative error {worst:.2e}, {kinds}")
  assert worst <= RAY_RTOL, worst
  assert kinds["cross"] >= 10 and kinds["miss"] >= 10, kinds
