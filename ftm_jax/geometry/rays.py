"""Ray shooting in linear images of a boxed H-polytope, by small batched LPs.

The set is ``P = {G x + o : x in F}`` in R^p with
``F = {x : A x <= b, A_eq x = b_eq, lower <= x <= upper}`` (a :class:`BoxedPolytope`; the equality
rows are optional). Without the rows P is a zonotope and :mod:`ftm_jax.geometry.zonotope` has it in
closed form; with them P has no closed-form facets, and

* the ray length along v, ``max{z >= 0 : z v in P}``, is the LP
  ``max z  s.t.  z v = G x + o,  A x + s = b,  A_eq x = b_eq,  lower <= x <= upper,  0 <= s,
  0 <= z <= z_cap`` over ``(z, x, s)`` (:func:`ray_program`), solved by
  :func:`ftm_jax.geometry.lp.solve`;
* the radius of the largest origin-centred ball in P is found by ray shooting
  (:func:`image_radius`, any dimension p): ``rho(u) >= R`` for every unit u, and with theta the
  covering angle of the direction set U in S^(p-1), ``R <= min_U rho <= R / cos(theta)``. Each ray's
  optimal dual is a supporting normal of P at the exit point; ``refine`` more rounds restart every
  ray along that normal (a local search; exact when one search reaches the nearest facet, whose foot
  point lies in it).

Docs: ``docs/methods.md`` ("LP path") states the bound's proof and what was measured.

References:
  Boyd, Vandenberghe, "Convex Optimization", Sec. 5.2 (LP duality).
  Graettinger, Krogh, "The acceleration radius", IEEE J. Robot. Autom. 4(1), 1988.
"""

from __future__ import annotations

import functools
import itertools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial import ConvexHull

from ftm_jax.geometry import linalg
from ftm_jax.geometry import lp as lpm

#: Size of the default direction set of :func:`image_radius` (Fibonacci sphere).
RADIUS_DIRECTIONS = 24
#: Extra rounds of the local search of :func:`image_radius`.
RADIUS_REFINE = 2


class BoxedPolytope(NamedTuple):
  """``F = {x : A x <= b, A_eq x = b_eq, lower <= x <= upper}`` (n variables, k inequality rows,
  e equality rows; k and e may be 0: the box).

  Attributes:
    a: (k, n) constraint matrix A.
    b: (k,) right-hand side.
    lower: (n,) lower bounds.
    upper: (n,) upper bounds.
    a_eq: optional (e, n) equality matrix (None: no equality rows).
    b_eq: optional (e,) its right-hand side.
  """
  a: jnp.ndarray
  b: jnp.ndarray
  lower: jnp.ndarray
  upper: jnp.ndarray
  a_eq: jnp.ndarray | None = None
  b_eq: jnp.ndarray | None = None

  @property
  def num_eq(self) -> int:
    return 0 if self.a_eq is None else int(self.a_eq.shape[0])


class RaySolution(NamedTuple):
  """Ray LPs solved (fields with the trailing batch ``(r, *batch)``).

  Attributes:
    length: the optimal z (meaningful where ``hit``).
    hit: the LP is optimal and the ray is bounded (its z stays below the cap).
    converged: optimal or certified infeasible (the ray misses P).
    missed: certified infeasible.
    residual: largest relative LP residual.
    dual: (p, r, *batch) duals of the ``z v = G x + o`` rows: a supporting normal at the exit point.
  """
  length: jnp.ndarray
  hit: jnp.ndarray
  converged: jnp.ndarray
  missed: jnp.ndarray
  residual: jnp.ndarray
  dual: jnp.ndarray


class ImageRadius(NamedTuple):
  """The radius of the largest origin-centred ball in P found by :func:`image_radius`.

  Attributes:
    radius: (*batch) the shortest ray shot: ``R <= radius <= R / cos(theta)``; 0 where the origin is
      outside P (a ray certified to miss) or where not converged.
    converged: (*batch) every ray LP finished (or one certified a miss: then R = 0 exactly).
    plane: (*batch) distance of the nearest supporting plane found (from the duals), a diagnostic.
    residual: (*batch) largest relative LP residual over the rays.
  """
  radius: jnp.ndarray
  converged: jnp.ndarray
  plane: jnp.ndarray
  residual: jnp.ndarray


def cast(box: BoxedPolytope, dtype) -> BoxedPolytope:
  return BoxedPolytope(*(None if v is None else jnp.asarray(v, dtype) for v in box))


def _eq_rows(box: BoxedPolytope, dtype):
  """``(A_eq (e, n), b_eq (e,))``, empty when the polytope has no equality rows."""
  n = box.lower.shape[0]
  if box.a_eq is None:
    return jnp.zeros((0, n), dtype), jnp.zeros((0,), dtype)
  return jnp.asarray(box.a_eq, dtype), jnp.asarray(box.b_eq, dtype)


def magnitude(box: BoxedPolytope):
  """``max(|lower|, |upper|)`` per variable."""
  return jnp.maximum(jnp.abs(box.lower), jnp.abs(box.upper))


def slack_cap(box: BoxedPolytope):
  """(k,) finite upper bounds on the slacks ``s = b - A x`` (the LP needs every bound finite).

  Twice the largest slack over the box, plus a floor ``sqrt(eps)`` times the row's scale: never
  binding for a feasible x.
  """
  dtype = box.lower.dtype
  k = box.a.shape[0]
  if k == 0:
    return jnp.zeros((0,), dtype)
  lo_ax = jnp.minimum(box.a * box.lower[None], box.a * box.upper[None])
  s_true = box.b - jnp.sum(lo_ax, axis=1)
  scale = jnp.abs(box.b) + jnp.abs(box.a) @ magnitude(box)
  return (2.0 * jnp.maximum(s_true, 0.0) + jnp.sqrt(jnp.finfo(dtype).eps) * scale
          + jnp.sqrt(jnp.finfo(dtype).tiny))


def slack_program(box: BoxedPolytope, cost) -> lpm.LinearProgram:
  """``min cost . (x, s)  s.t.  A x + s = b,  A_eq x = b_eq,  lower <= x <= upper,
  0 <= s <= slack_cap``.

  Args:
    box: the polytope (unbatched).
    cost: (n + k, *batch) objective.
  """
  k, n = box.a.shape
  dtype = box.lower.dtype
  nb = jnp.ndim(cost) - 1
  bc = lambda v, core: jnp.broadcast_to(linalg.pad_batch(v, core, nb),
                                        v.shape[:core] + jnp.shape(cost)[1:])
  a_eq, b_eq = _eq_rows(box, dtype)
  a = jnp.concatenate([jnp.concatenate([box.a, jnp.eye(k, dtype=dtype)], axis=1),
                       jnp.concatenate([a_eq, jnp.zeros((a_eq.shape[0], k), dtype)], axis=1)])
  b = jnp.concatenate([box.b, b_eq])
  lower = jnp.concatenate([box.lower, jnp.zeros((k,), dtype)])
  upper = jnp.concatenate([box.upper, slack_cap(box)])
  return lpm.LinearProgram(cost, bc(a, 2), bc(b, 1), bc(lower, 1), bc(upper, 1))


def ray_program(dirs, gen, offset, box: BoxedPolytope, z_cap) -> lpm.LinearProgram:
  """The ray LP ``max z s.t. z dirs = gen x + offset, x in F`` over ``(z, x, s)`` (minimising -z).

  Args:
    dirs: (p, r, *batch) the ray direction of each of r LPs, in the p-dimensional image space.
    gen: (p, n, *batch) the linear map G.
    offset: (p, *batch) the constant term o.
    box: the polytope F (unbatched).
    z_cap: (r, *batch) an upper bound on z never binding for a bounded ray (:func:`ray_cap`).

  Returns:
    The LP with trailing batch ``(r, *batch)``: 1 + n + k variables, p + k + e rows.
  """
  dtype = dirs.dtype
  p, r = dirs.shape[:2]
  n = gen.shape[1]
  k = box.a.shape[0]
  batch = jnp.broadcast_shapes(dirs.shape[2:], gen.shape[2:], offset.shape[1:], z_cap.shape[1:])
  full = (r,) + batch
  nb = len(full)
  bc = lambda v, core: jnp.broadcast_to(linalg.pad_batch(v, core, nb), v.shape[:core] + full)
  top = jnp.concatenate([bc(dirs[:, None], 2), -bc(jnp.expand_dims(gen, 2), 2),
                         jnp.zeros((p, k) + full, dtype)], axis=1)
  bottom = jnp.concatenate([jnp.zeros((k, 1) + full, dtype), bc(box.a, 2),
                            bc(jnp.eye(k, dtype=dtype), 2)], axis=1)
  a_eq, b_eq = _eq_rows(box, dtype)
  e = a_eq.shape[0]
  eq = jnp.concatenate([jnp.zeros((e, 1) + full, dtype), bc(a_eq, 2),
                        jnp.zeros((e, k) + full, dtype)], axis=1)
  a = jnp.concatenate([top, bottom, eq], axis=0)
  b = jnp.concatenate([bc(jnp.expand_dims(offset, 1), 1), bc(box.b, 1), bc(b_eq, 1)], axis=0)
  c = jnp.zeros((1 + n + k,), dtype).at[0].set(-1.0)
  lower = jnp.concatenate([jnp.zeros((1,), dtype), box.lower, jnp.zeros((k,), dtype)])
  upper = jnp.concatenate([bc(z_cap, 0)[None], bc(jnp.concatenate([box.upper, slack_cap(box)]), 1)],
                          axis=0)
  return lpm.LinearProgram(c=bc(c, 1), a=a, b=b, lower=bc(lower, 1), upper=upper)


def ray_cap(dirs, gen, offset, box: BoxedPolytope, vscale=None):
  """A finite upper bound on the ray length for :func:`ray_program`, 2x a valid bound.

  ``z v = G x + o`` gives ``z = v.(G x + o)/|v|^2 <= max_{x in box} v.(G x + o)/|v|^2`` (closed form,
  and tight on box limits), so the bound never binds for a bounded ray; being tight, it also scales
  the LP's z column well (the LP's absolute tolerance on ``z / z_cap`` is then a relative one on z).
  A floor ``sqrt(eps) |G| |x|_max / |v|`` keeps it positive; ``|v|`` is floored at ``eps vscale``,
  and a solution near such a huge cap is reported as unbounded.

  Args:
    dirs: (p, r, *batch) ray directions v.
    gen: (p, n, *batch) G.
    offset: (p, *batch) o.
    box: the polytope (its box bounds are used).
    vscale: optional (*batch) scale of ``|v|`` (e.g. ``|J|_F``); default 1.

  Returns:
    (r, *batch) caps.
  """
  dtype = dirs.dtype
  eps, tiny = jnp.finfo(dtype).eps, jnp.sqrt(jnp.finfo(dtype).tiny)
  nb = dirs.ndim - 2
  vv = linalg.sum_leading(dirs * dirs)  # (r, *batch)
  gen_r = jnp.expand_dims(gen, 2)  # (p, n, 1, *batch)
  w = linalg.sum_leading(gen_r * dirs[:, None])  # (n, r, *batch): G^T v
  lo = linalg.pad_batch(box.lower, 1, nb + 1)
  hi = linalg.pad_batch(box.upper, 1, nb + 1)
  top = linalg.sum_leading(jnp.maximum(w * lo, w * hi)) + linalg.sum_leading(
      jnp.expand_dims(offset, 1) * dirs)
  bound = linalg.sum_leading(linalg.norm_leading(gen_r)
                             * linalg.pad_batch(magnitude(box), 1, nb + 1)) \
      + linalg.norm_leading(jnp.expand_dims(offset, 1))
  norm = jnp.sqrt(vv)
  scale = jnp.maximum(bound, tiny)
  vmin = jnp.maximum(eps * (1.0 if vscale is None else vscale), tiny)
  safe = jnp.maximum(norm, vmin)
  return 2.0 * jnp.maximum(top, 0.0) / (safe * safe) + jnp.sqrt(eps) * scale / safe + tiny


def shoot(dirs, gen, offset, box: BoxedPolytope, *, iterations: int = lpm.DEFAULT_ITERATIONS,
          tol=None, vscale=None) -> RaySolution:
  """Ray lengths ``max{z >= 0 : z v in P}`` along each column of ``dirs`` (p, r, *batch) by LP.

  Args:
    dirs: (p, r, *batch) directions (need not be unit: z is in units of their length).
    gen: (p, n, *batch) G.
    offset: (p, *batch) o.
    box: F (unbatched).
    iterations: fixed interior-point iterations.
    tol: LP tolerance (default :func:`ftm_jax.geometry.lp.default_tol`).
    vscale: see :func:`ray_cap`.

  Returns:
    A :class:`RaySolution`.
  """
  prog = ray_program(dirs, gen, offset, box, ray_cap(dirs, gen, offset, box, vscale))
  sol = lpm.solve(prog, iterations=iterations, tol=tol)
  bounded = sol.x[0] < 0.75 * prog.upper[0]
  return RaySolution(length=-sol.value, hit=sol.optimal & bounded, converged=sol.converged,
                     missed=sol.status == lpm.INFEASIBLE, residual=sol.residual,
                     dual=sol.y[:dirs.shape[0]])


def image_radius(gen, offset, box: BoxedPolytope, *, directions=None, refine: int = RADIUS_REFINE,
                 iterations: int = lpm.DEFAULT_ITERATIONS, tol=None) -> ImageRadius:
  """Radius of the largest origin-centred ball in ``P = {G x + o : x in F}`` (an image in R^p), by
  ray shooting along a direction set and ``refine`` rounds of restarts along the supporting normals.

  Args:
    gen: (p, n, *batch) G.
    offset: (p, *batch) o.
    box: F (unbatched).
    directions: (K, p) unit directions surrounding the origin; default (p = 3 only)
      ``sphere_directions(RADIUS_DIRECTIONS)``; :func:`cross_cube_directions` for any p. Its
      :func:`covering_angle` theta gives ``R <= radius <= R / cos(theta)``.
    refine: extra rounds of K rays, each along the normal of the plane its previous LP found.
    iterations: fixed interior-point iterations per ray LP.
    tol: LP tolerance.

  Returns:
    An :class:`ImageRadius`.
  """
  dtype = gen.dtype
  nb = gen.ndim - 2
  if directions is None and gen.shape[0] != 3:
    raise ValueError(f"give a direction set for a {gen.shape[0]}-dimensional image")
  u = jnp.asarray(sphere_directions() if directions is None else directions, dtype)  # (K, p)
  if u.shape[1] != gen.shape[0]:
    raise ValueError(f"directions of dimension {u.shape[1]} for a {gen.shape[0]}-dimensional image")
  inf = jnp.asarray(jnp.inf, dtype)
  fmin = lambda x: linalg.fold(jnp.minimum, x)

  def one_round(_, carry):
    dirs, ray_min, best, all_conv, any_miss, worst = carry
    sol = shoot(dirs, gen, offset, box, iterations=iterations, tol=tol)
    y = sol.dual
    ny = linalg.norm_leading(y)
    yu = linalg.sum_leading(y * dirs)
    safe = jnp.where(ny > 0, ny, 1.0)
    z = sol.length
    plane = jnp.minimum(jnp.where(ny > 0, z * jnp.abs(yu) / safe, z), z)  # h(a)/|a| <= z
    normal = jnp.where(yu > 0, 1.0, -1.0)[None] * y / safe[None]  # unit a with a.u > 0
    normal = jnp.where((ny > 0)[None], normal, dirs)
    ray_min = jnp.minimum(ray_min, fmin(jnp.where(sol.hit, z, inf)))
    best = jnp.minimum(best, fmin(jnp.where(sol.hit, plane, inf)))
    all_conv = all_conv & linalg.fold(jnp.logical_and, sol.converged)
    any_miss = any_miss | linalg.fold(jnp.logical_or, sol.missed)
    worst = jnp.maximum(worst, linalg.fold(jnp.maximum, sol.residual))
    # every ray restarts along the unit normal of the supporting plane its LP found
    return jnp.where(sol.hit[None], normal, dirs), ray_min, best, all_conv, any_miss, worst

  bshape = gen.shape[2:]
  dirs = jnp.broadcast_to(u.T.reshape(u.T.shape + (1,) * nb), u.T.shape + bshape)
  carry = (dirs, jnp.full(bshape, inf), jnp.full(bshape, inf), jnp.ones(bshape, bool),
           jnp.zeros(bshape, bool), jnp.zeros(bshape, dtype))
  _, ray_min, best, all_conv, any_miss, worst = jax.lax.fori_loop(0, 1 + int(refine), one_round,
                                                                  carry)
  good = all_conv & ~any_miss & jnp.isfinite(ray_min)
  return ImageRadius(radius=jnp.where(good, jnp.maximum(ray_min, 0.0), 0.0),
                     converged=all_conv | any_miss,
                     plane=jnp.where(good, jnp.maximum(best, 0.0), 0.0), residual=worst)


# ------------------------------------------------------------------------------ direction sets

@functools.lru_cache(maxsize=None)
def _fibonacci(k: int) -> np.ndarray:
  i = np.arange(k, dtype=np.float64)
  zc = 1.0 - (2.0 * i + 1.0) / k
  rad = np.sqrt(np.maximum(0.0, 1.0 - zc * zc))
  phi = i * np.pi * (3.0 - np.sqrt(5.0))
  out = np.stack([rad * np.cos(phi), rad * np.sin(phi), zc], axis=1)
  out.setflags(write=False)
  return out


def sphere_directions(k: int = RADIUS_DIRECTIONS) -> np.ndarray:
  """k quasi-uniform unit vectors on the sphere (Fibonacci lattice), (k, 3) float64."""
  if k < 4:
    raise ValueError(f"need at least 4 directions to surround the origin, got {k}")
  return _fibonacci(int(k)).copy()


def cross_cube_directions(dim: int) -> np.ndarray:
  """The ``2 dim + 2^dim`` unit vectors ``+-e_i`` and ``(+-1, ..., +-1) / sqrt(dim)`` in R^dim (the
  vertices of the cross-polytope and of the cube), (K, dim) float64: a symmetric direction set for
  :func:`image_radius` in any dimension (dim = 6: 76 directions, covering angle 47.6 degrees; see
  :func:`covering_angle`)."""
  if not 2 <= dim <= 10:
    raise ValueError(f"dimension must be 2..10, got {dim}")
  axes = np.concatenate([np.eye(dim), -np.eye(dim)])
  signs = np.asarray(list(itertools.product((1.0, -1.0), repeat=dim))) / np.sqrt(dim)
  return np.concatenate([axes, signs])


def covering_angle(directions) -> float:
  """Covering angle theta of a unit direction set: every unit vector is within theta of one of them.

  The points of the sphere farthest from the set are the vertices of its spherical Voronoi diagram,
  i.e. the circumcentres of its spherical Delaunay cells, which are the facets of the convex hull of
  the set: theta is the largest ``arccos(h)`` over hull facets ``{x : a.x = h}`` (|a| = 1). In R^3 by
  brute force over all triples (O(k^4) work: meant for sets of up to a few hundred directions); in
  other dimensions from Qhull's facets (``scipy.spatial.ConvexHull``).

  Args:
    directions: (k, d) directions (normalised here).

  Returns:
    theta in radians (pi/2 or more if the set does not surround the origin).
  """
  p = np.asarray(directions, np.float64)
  p = p / np.linalg.norm(p, axis=1, keepdims=True)
  if p.shape[1] != 3:
    eq = ConvexHull(p).equations  # a.x + c <= 0 inside, |a| = 1: the facet's offset is -c
    return float(np.arccos(np.clip(-eq[:, -1], -1.0, 1.0)).max())
  k = p.shape[0]
  worst = 0.0
  triples = np.asarray(list(itertools.combinations(range(k), 3)), dtype=np.int64)
  for start in range(0, len(triples), 20000):
    t = triples[start:start + 20000]
    a = np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])
    na = np.linalg.norm(a, axis=1)
    keep = na > 1e-12
    a, t = a[keep] / na[keep, None], t[keep]
    h = np.einsum("td,td->t", a, p[t[:, 0]])
    side = p @ a.T - h[None]  # (k, T)
    below = (side <= 1e-12).all(axis=0)
    above = (side >= -1e-12).all(axis=0)
    hs = np.concatenate([h[below], -h[above]])
    if hs.size:
      worst = max(worst, float(np.arccos(np.clip(hs, -1.0, 1.0)).max()))
  return worst
