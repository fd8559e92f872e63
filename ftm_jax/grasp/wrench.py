"""Grasp wrench quality with the hand's own force limits: friction pyramids and fingertip force
polytopes, by batched fixed-iteration LPs.

A grasp has contacts i = 1..c at points ``p_i`` (hand frame) with *inward* unit normals ``n_i``
(the direction a finger pushes), friction coefficient ``mu``, and each finger in a pose with
fingertip Jacobian ``J_i``. The force ``f_i`` finger i applies to the object must lie

* in the friction cone ``{f : |f - (n.f) n| <= mu n.f}``, here its inscribed pyramid of k edges

      Pyr_i = {sum_j lambda_j e_ij : lambda >= 0},   e_ij = n_i + mu (cos t_j u_i + sin t_j v_i),
      t_j = 2 pi j / k,

  (``u_i, v_i`` a tangent basis). Its edges lie on the cone, so ``Pyr_i`` is inside it: an inner
  (conservative) approximation. The largest cone inside the pyramid has half-angle tangent
  ``mu cos(pi / k)`` (the pyramid's facets are at that distance from the axis): k = 8 keeps 92.4 %
  of mu, k = 4 70.7 %;
* and in the fingertip force polytope of that finger at its pose, the exact zonotope of the
  projection model (paper eq. 14) ``P_i = J_i^{+T} (C_i [f_min, f_max]^n - bias)``, kept in the
  engine's QR form (:mod:`ftm_jax.metrics.force`): with ``J^T = Q R``,
  ``f in P  <=>  R f = Q^T (C mid - bias) + Q^T C diag(half) u`` for some ``|u|_inf <= 1``.
  (Parallel generators, e.g. C4's identical columns 4 and 8, are merged into one: the same set.)

The object wrench of contact forces is ``w = sum_i G_i f_i`` with the grasp matrix

    G_i = [ I_3 ; [p_i - x_c]_x / L ]        (6 x 3; w = [force (N); torque / L (N)])

about the object's centre (of mass) ``x_c``, with a torque scale L (m) that puts torques in newtons:
a torque ``tau`` counts like the force ``tau / L`` at the lever arm L. The default L is the object's
size (the largest contact distance from its centre), so a unit wrench ball weighs a torque like the
force that would produce it at the contacts, and the quality does not change when the grasp is
scaled (Ferrari and Canny's choice of the largest contact lever arm; Roa and Suarez 2015, Sec. 3.2).

The set of object wrenches the grasp can *apply*, ``W = {sum_i G_i f_i : f_i in Pyr_i ∩ P_i}``, is a
projection of the H-polytope of the variables ``x = (u_1..u_c, lambda_1..lambda_c)``

    R_i E_i lambda_i - Q_i^T C_i diag(half_i) u_i = Q_i^T (C_i mid_i - bias_i),
    -1 <= u <= 1,  0 <= lambda_i <= cap_i

(``E_i`` the edges as columns; ``cap_i = 2 h_{P_i}(n_i)`` bounds ``sum_j lambda_ij = n_i.f_i``), a
:class:`ftm_jax.geometry.rays.BoxedPolytope` with equality rows. The grasp resists a disturbance
wrench ``d`` (applied to the object by the world) when ``-d in W``. Measures:

* **largest resisted disturbance along a direction** ``d`` (unit, scaled units):
  ``s(d) = max{s >= 0 : -s d in W}``, one ray LP (:func:`resistance`; exact to the LP tolerance).
  The object's weight in any direction is the force part of ``d``;
* **wrench quality** ``Q = max{r : B(0, r) in W}`` (N): the radius of the largest origin-centred
  ball of wrenches the grasp resists in every direction, Ferrari and Canny's epsilon metric with the
  tendon-limited force sets ``Pyr_i ∩ P_i`` in place of unit-bounded contact forces (the issue Krug,
  Bekiroglu and Roa (2017) raise about force bounds); 0 when some wrench direction cannot be
  resisted at all (the origin is not inside W: e.g. every contact on one side). Computed by ray
  shooting (:func:`ftm_jax.geometry.rays.image_radius` in R^6, :func:`quality`): rays along
  :data:`DIRECTIONS` (the 76 directions ``+-e_i``, ``(+-1,..,+-1)/sqrt 6``, covering angle 47.6
  degrees), then ``refine`` rounds restarting each ray along the supporting normal its LP's dual
  found; ``Q <= Q_lp <= Q / cos(47.6 deg) = 1.48 Q`` a priori, exact when a restart reaches the
  nearest facet (a local search, ``docs/methods.md``).

Every value is a :func:`ftm_jax.geometry.lp.solve` optimum: jit/vmap-able, and differentiable in the
contact points, normals and polytopes by the envelope theorem (the directions chosen by the
refinement held fixed).

References:
  Ferrari, Canny, "Planning optimal grasps", ICRA 1992.
  Krug, Bekiroglu, Roa, "Grasp quality evaluation done right: how assumed contact force bounds
  affect wrench-based quality metrics", ICRA 2017.
  Roa, Suarez, "Grasp quality measures: review and performance", Autonomous Robots 38, 2015.
  Li et al. 2024, eq. 14 (the fingertip force polytope).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

from ftm_jax.geometry import linalg
from ftm_jax.geometry import lp as lpm
from ftm_jax.geometry import rays
from ftm_jax.geometry import zonotope as zt

#: Default number of friction-pyramid edges.
PYRAMID_EDGES = 8
#: Default direction set of :func:`quality`: ``+-e_i`` and ``(+-1, ..., +-1) / sqrt(6)`` in R^6.
DIRECTIONS = rays.cross_cube_directions(6)
#: Its covering angle (rad), by :func:`ftm_jax.geometry.rays.covering_angle`: 47.6 degrees.
COVERING_ANGLE = 0.8313
#: Refinement rounds of :func:`quality`.
REFINE = 2
#: Interior-point iterations of the wrench LPs (15 rows, up to ~50 variables for three fingers;
#: tests/grasp/test_wrench.py checks that float64 reaches 1e-9 against HiGHS with it).
ITERATIONS = 40
#: Standard gravity (m/s^2), for weights.
GRAVITY = 9.81


def default_tol(dtype) -> float:
  """LP tolerance of the wrench LPs: 1e-13 in float64 (the solver's default 1e-10 leaves ~1e-8
  relative error on ray lengths whose cap is far above them, 1e-12 still up to 3e-9 on some
  grasps; 1e-13 reaches 1e-9 against HiGHS, tests/grasp/test_wrench.py; 1e-15 no longer
  converges), the solver's 1e-4 in float32."""
  return 1e-13 if jnp.finfo(dtype).bits >= 64 else lpm.default_tol(dtype)


class FingertipPolytope(NamedTuple):
  """One finger's force polytope at a pose, in the QR form: ``f in P`` iff
  ``r f = centre + generators u`` for some ``|u|_inf <= 1`` (leading contact axes allowed).

  Attributes:
    r: (..., 3, 3) R of ``J^T = Q R`` (upper triangular).
    centre: (..., 3) ``Q^T (C mid - bias)``.
    generators: (..., 3, n) ``Q^T C diag(half)`` (merged parallel columns; zero columns pad).
    ok: (...) bool, False where ``J J^T`` is singular to working precision: the finger then
      applies no force (its force set is {0}, as the projection model's peak forces are 0 there).
  """
  r: jnp.ndarray
  centre: jnp.ndarray
  generators: jnp.ndarray
  ok: jnp.ndarray


class Contacts(NamedTuple):
  """A grasp's contacts (hand frame).

  Attributes:
    points: (c, 3) contact points (m).
    normals: (c, 3) inward unit normals (the direction a finger pushes).
    centre: (3,) the point wrenches are taken about (the object's centre of mass) (m).
    scale: () the torque scale L (m).
  """
  points: jnp.ndarray
  normals: jnp.ndarray
  centre: jnp.ndarray
  scale: jnp.ndarray


class WrenchSet(NamedTuple):
  """``W = {gen x : x in box}``: the object wrenches a grasp can apply (module docstring).

  Attributes:
    gen: (6, N) the map from the LP variables ``x = (u, lambda)`` to wrenches.
    box: the :class:`~ftm_jax.geometry.rays.BoxedPolytope` of x (equality rows, bounds).
    edges: (c, k, 3) the friction pyramids' edges.
  """
  gen: jnp.ndarray
  box: rays.BoxedPolytope
  edges: jnp.ndarray

  @property
  def sizes(self) -> tuple[int, int, int]:
    """``(c, n, k)``: contacts, generators per contact, edges per pyramid (from the shapes)."""
    c, k = self.edges.shape[:2]
    return c, self.gen.shape[1] // c - k, k


class Resistance(NamedTuple):
  """Largest disturbances resisted, one per direction (leading axis r).

  Attributes:
    value: (r,) ``s(d)`` in units of the direction's length (N for unit directions); 0 where the
      grasp cannot resist any disturbance along d (the ray LP is infeasible) or not converged.
    resisted: (r,) bool: the LP is optimal (then ``value`` holds); False when the grasp cannot
      resist d even at zero magnitude (infeasible: then value 0) or did not converge.
    converged: (r,) bool: optimal or certified infeasible.
    forces: (r, c, 3) contact forces at ``s(d)`` (N), ``f_i = E_i lambda_i``.
    activation: (r, c, n) the generator coordinates u at ``s(d)``.
    residual: (r,) largest relative LP residual.
  """
  value: jnp.ndarray
  resisted: jnp.ndarray
  converged: jnp.ndarray
  forces: jnp.ndarray
  activation: jnp.ndarray
  residual: jnp.ndarray


# ---------------------------------------------------------------------------- fingertip polytopes

def torque_zonotope(coupling, f_min, f_max) -> tuple[np.ndarray, np.ndarray]:
  """``P_tau = C [f_min, f_max]^n`` (eq. 13) as centre (m,) and generators (m, n'), with parallel
  generators merged (``g_a + s g_b``, s the sign that adds their lengths: the same zonotope).

  Numpy, from a finger's static specification.
  """
  c = np.asarray(coupling, np.float64)
  n = c.shape[1]
  lo = np.broadcast_to(np.asarray(f_min, np.float64), (n,))
  hi = np.broadcast_to(np.asarray(f_max, np.float64), (n,))
  centre = c @ ((lo + hi) / 2.0)
  g = c * ((hi - lo) / 2.0)[None, :]
  merged: list[np.ndarray] = []
  for k in range(n):
    v = g[:, k]
    nv = np.linalg.norm(v)
    if nv == 0:
      continue
    for i, w in enumerate(merged):
      cos = float(v @ w) / (nv * np.linalg.norm(w))
      if abs(abs(cos) - 1.0) < 1e-12:
        merged[i] = w + math.copysign(1.0, cos) * v
        break
    else:
      merged.append(v.copy())
  return centre, np.stack(merged, axis=1)


def fingertip_polytope(jac, torque_centre, torque_generators, *, bias=None) -> FingertipPolytope:
  """A finger's :class:`FingertipPolytope` at a pose, from its (3, m) fingertip Jacobian.

  Args:
    jac: (3, m) translational fingertip Jacobian (hand frame).
    torque_centre: (m,) the torque zonotope's centre (:func:`torque_zonotope`).
    torque_generators: (m, n) its generators.
    bias: optional (m,) joint-torque bias (gravity), subtracted.

  Returns:
    The polytope (no leading axes).
  """
  chex.assert_rank(jac, 2)
  chex.assert_axis_dimension(jac, 0, 3)
  qt, r, ok = linalg.thin_qr(jac)
  tc = torque_centre if bias is None else torque_centre - bias
  return FingertipPolytope(r, qt @ tc, qt @ torque_generators, ok)


def pad_generators(poly: FingertipPolytope, n: int) -> FingertipPolytope:
  """The polytope with zero generator columns appended up to n (the same set)."""
  extra = n - poly.generators.shape[-1]
  if extra < 0:
    raise ValueError(f"cannot pad {poly.generators.shape[-1]} generators down to {n}")
  pad = jnp.zeros(poly.generators.shape[:-1] + (extra,), poly.generators.dtype)
  return poly._replace(generators=jnp.concatenate([poly.generators, pad], axis=-1))


def _back3(r, b, ok):
  """``R^{-1} b`` for an upper-triangular (3, 3) R and (3, ...) b (0 where not ok)."""
  d = [jnp.where(ok, r[k, k], 1.0) for k in range(3)]
  x2 = b[2] / d[2]
  x1 = (b[1] - r[1, 2] * x2) / d[1]
  x0 = (b[0] - r[0, 1] * x1 - r[0, 2] * x2) / d[0]
  return jnp.where(ok, jnp.stack([x0, x1, x2]), 0.0)


def force_zonotope(poly: FingertipPolytope) -> zt.Zonotope:
  """The fingertip force polytope as a zonotope in force space, ``J^{+T} P_tau`` (one contact):
  centre ``R^{-1} centre``, generators ``R^{-1} generators`` ({0} where not ok)."""
  return zt.Zonotope(_back3(poly.r, poly.centre, poly.ok),
                     _back3(poly.r, poly.generators, poly.ok))


def zonotope_support(z: zt.Zonotope, a):
  """``h(a) = a.c + sum_k |a.g_k|`` of a force zonotope (centre (3,), generators (3, n)) at (3,) a."""
  return a @ z.center + jnp.sum(jnp.abs(a @ z.generators))


# ------------------------------------------------------------------------------ contact geometry

def tangent_basis(normal):
  """Unit tangents ``(u, v)`` with ``(u, v, n)`` right-handed, for a unit (3,) normal: u is n crossed
  with the coordinate axis least aligned with it (a fixed rule; the pyramid turns with it)."""
  k = jnp.argmin(jnp.abs(normal))
  axis = jax.nn.one_hot(k, 3, dtype=normal.dtype)
  u = jnp.cross(normal, axis)
  u = u / jnp.linalg.norm(u)
  return u, jnp.cross(normal, u)


def pyramid(normal, mu, k: int = PYRAMID_EDGES):
  """The inscribed friction pyramid of a unit inward normal: edges and outward facet normals.

  Args:
    normal: (3,) unit inward normal n.
    mu: friction coefficient.
    k: number of edges (>= 3).

  Returns:
    ``(edges (k, 3), facets (k, 3))``: ``e_j = n + mu (cos t_j u + sin t_j v)``; facet j (between
    ``e_j`` and ``e_{j+1}``) is ``{f : a_j . f <= 0}`` with unit ``a_j``.
  """
  if k < 3:
    raise ValueError(f"a friction pyramid needs at least 3 edges, got {k}")
  u, v = tangent_basis(normal)
  t = 2.0 * jnp.pi * jnp.arange(k, dtype=normal.dtype) / k
  edges = normal[None] + mu * (jnp.cos(t)[:, None] * u[None] + jnp.sin(t)[:, None] * v[None])
  a = jnp.cross(edges, jnp.roll(edges, -1, axis=0))
  a = a * jnp.where(a @ normal > 0, -1.0, 1.0)[:, None]
  return edges, a / jnp.linalg.norm(a, axis=1, keepdims=True)


def cross_matrix(r):
  """``[r]_x`` (3, 3): ``[r]_x f = r x f``."""
  z = jnp.zeros_like(r[0])
  return jnp.stack([jnp.stack([z, -r[2], r[1]]), jnp.stack([r[2], z, -r[0]]),
                    jnp.stack([-r[1], r[0], z])])


def grasp_matrix(points, centre, scale):
  """``G_i = [I ; [p_i - x_c]_x / L]`` (c, 6, 3) for (c, 3) points."""
  eye = jnp.eye(3, dtype=points.dtype)
  return jnp.stack([jnp.concatenate([eye, cross_matrix(p - centre) / scale]) for p in points])


def wrench(points, centre, scale, forces):
  """The object wrench ``sum_i G_i f_i`` (6,) of (c, 3) contact forces."""
  g = grasp_matrix(points, centre, scale)
  return jnp.sum(jnp.einsum("cij,cj->ci", g, forces), axis=0)


# ---------------------------------------------------------------------------------- the LP model

def wrench_set(contacts: Contacts, polys: FingertipPolytope, mu, k: int = PYRAMID_EDGES
               ) -> WrenchSet:
  """The :class:`WrenchSet` of a grasp (module docstring).

  Args:
    contacts: the contacts (c of them).
    polys: their fingertip polytopes, stacked on a leading contact axis (c, ...), one generator
      count n (:func:`pad_generators`).
    mu: friction coefficient (> 0).
    k: pyramid edges.

  Returns:
    The wrench set.
  """
  pts, nrm = contacts.points, contacts.normals
  c = pts.shape[0]
  chex.assert_shape(nrm, (c, 3))
  chex.assert_shape(polys.r, (c, 3, 3))
  n = polys.generators.shape[-1]
  dtype = pts.dtype
  edges = jnp.stack([pyramid(nrm[i], mu, k)[0] for i in range(c)])          # (c, k, 3)
  g = grasp_matrix(pts, contacts.centre, contacts.scale)                      # (c, 6, 3)
  ge = jnp.einsum("cij,ckj->cik", g, edges)                                   # (c, 6, k)
  re = jnp.einsum("cij,ckj->cik", polys.r, edges)                             # (c, 3, k)
  zeros_u = jnp.zeros((6, c * n), dtype)
  gen = jnp.concatenate([zeros_u, jnp.concatenate(list(ge), axis=1)], axis=1)  # (6, c (n + k))
  rows = []
  for i in range(c):
    u_blk = [jnp.zeros((3, n), dtype)] * c
    u_blk[i] = -polys.generators[i]
    l_blk = [jnp.zeros((3, k), dtype)] * c
    l_blk[i] = re[i]
    rows.append(jnp.concatenate(u_blk + l_blk, axis=1))
  a_eq = jnp.concatenate(rows, axis=0)                                        # (3c, c (n + k))
  b_eq = polys.centre.reshape(-1)
  # sum_j lambda_ij = n_i . f_i <= h_{P_i}(n_i); 0 for a singular finger (its force set is {0})
  cap = []
  for i in range(c):
    zi = force_zonotope(FingertipPolytope(polys.r[i], polys.centre[i], polys.generators[i],
                                          polys.ok[i]))
    h = zonotope_support(zi, nrm[i])
    scale = jnp.abs(nrm[i] @ zi.center) + jnp.sum(jnp.abs(nrm[i] @ zi.generators))
    tiny = jnp.sqrt(jnp.finfo(dtype).eps) * scale + jnp.sqrt(jnp.finfo(dtype).tiny)
    cap.append(jnp.where(polys.ok[i], 2.0 * jnp.maximum(h, 0.0) + tiny, 0.0))
  cap = jnp.stack(cap)
  lower = jnp.concatenate([-jnp.ones((c * n,), dtype), jnp.zeros((c * k,), dtype)])
  upper = jnp.concatenate([jnp.ones((c * n,), dtype), jnp.repeat(cap, k)])
  box = rays.BoxedPolytope(jnp.zeros((0, c * (n + k)), dtype), jnp.zeros((0,), dtype), lower,
                           upper, a_eq, b_eq)
  return WrenchSet(gen, box, edges)


def resistance(ws: WrenchSet, disturbances, *, iterations: int = ITERATIONS, tol=None
               ) -> Resistance:
  """The largest resisted disturbance along each direction: ``s(d) = max{s >= 0 : -s d in W}``.

  Args:
    ws: the grasp's :class:`WrenchSet`.
    disturbances: (r, 6) disturbance wrenches ``d = [force; torque / L]`` applied to the object.
    iterations: interior-point iterations.
    tol: LP tolerance (default :func:`default_tol`).

  Returns:
    A :class:`Resistance`.
  """
  chex.assert_rank(disturbances, 2)
  chex.assert_axis_dimension(disturbances, 1, 6)
  c, n, k = ws.sizes
  dirs = -jnp.asarray(disturbances, ws.gen.dtype).T                            # (6, r)
  zero = jnp.zeros((6,), ws.gen.dtype)
  prog = rays.ray_program(dirs, ws.gen, zero, ws.box, rays.ray_cap(dirs, ws.gen, zero, ws.box))
  sol = lpm.solve(prog, iterations=iterations,
                  tol=default_tol(ws.gen.dtype) if tol is None else tol)
  bounded = sol.x[0] < 0.75 * prog.upper[0]
  resisted = sol.optimal & bounded
  x = sol.x[1:1 + c * (n + k)]                                                 # (c (n + k), r)
  u = x[:c * n].reshape(c, n, -1)
  lam = x[c * n:].reshape(c, k, -1)
  forces = jnp.einsum("ckj,ckr->rcj", ws.edges, lam)
  return Resistance(value=jnp.where(resisted, -sol.value, 0.0), resisted=resisted,
                    converged=sol.converged, forces=forces, activation=jnp.moveaxis(u, -1, 0),
                    residual=sol.residual)


def quality(ws: WrenchSet, *, directions=None, refine: int = REFINE,
            iterations: int = ITERATIONS, tol=None) -> rays.ImageRadius:
  """The wrench quality ``Q = max{r : B(0, r) in W}`` (N) by ray shooting with restarts.

  Args:
    ws: the grasp's :class:`WrenchSet`.
    directions: (K, 6) unit directions surrounding the origin (default :data:`DIRECTIONS`, covering
      angle theta = 47.6 deg: ``Q <= radius <= Q / cos(theta)``).
    refine: rounds restarting every ray along the supporting normal its LP found.
    iterations: interior-point iterations per ray LP.
    tol: LP tolerance (default :func:`default_tol`).

  Returns:
    An :class:`~ftm_jax.geometry.rays.ImageRadius` (``radius`` is Q; 0 when the origin is not
    inside W, e.g. a disturbance direction no contact force can resist).
  """
  dirs = DIRECTIONS if directions is None else directions
  zero = jnp.zeros((6,), ws.gen.dtype)
  return rays.image_radius(ws.gen, zero, ws.box, directions=dirs, refine=refine,
                           iterations=iterations,
                           tol=default_tol(ws.gen.dtype) if tol is None else tol)


def force_directions() -> np.ndarray:
  """(6, 6) unit disturbance wrenches: a force along +x, +y, +z, -x, -y, -z of the hand frame at the
  object's centre of mass (no torque). The object's weight ``m g`` is held in direction i when
  ``resistance(...).value[i] >= m g``."""
  return np.concatenate([np.concatenate([np.eye(3), -np.eye(3)]), np.zeros((6, 3))], axis=1)
