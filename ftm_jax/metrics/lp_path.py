"""Shared actuators: the metrics for general tendon-force limits, by fixed-iteration LPs.

With box limits ``f_min <= f <= f_max`` the force and acceleration sets are zonotopes, and
:mod:`ftm_jax.metrics.force` / :mod:`ftm_jax.metrics.dynamic` compute them exactly. Shared actuators
(one motor on an antagonistic pair, a force budget ``sum f <= F``) put the tendon forces in a general
H-polytope, a :class:`TendonPolytope`::

    F = {f : A f <= b,  f_min <= f <= f_max}

whose images have no closed-form facets. Each metric is then a set of ray LPs
(:mod:`ftm_jax.geometry.rays`, solved by :mod:`ftm_jax.geometry.lp`):

* peak force along d (eq. 17): ``model="projection"`` (eq. 14, ``P = J^{+T} (C F - bias)``) shoots
  along ``R d`` in ``Q^T (C F - bias)`` (``J^T = Q R``, the exact path's form);
  ``model="equilibrium"`` (``P = {x : J^T x in C F - bias}``) along ``J^T d`` in ``C F - bias``;
* ``R(P_acc)`` (eq. 20): :func:`ftm_jax.geometry.rays.image_radius` on ``J M^{-1} (C F - bias)``,
  with ``R <= R_lp <= R / cos(theta)`` a priori and exact when its local search reaches the nearest
  facet (``docs/methods.md``, "LP path").

Defined values: a ray certified to miss P gives 0 with ``hit = False`` and ``converged = True``; an LP
that did not converge gives 0, ``hit = False``, ``converged = False``; nothing returns NaN.
:func:`check_constraints` rejects, when a spec is made, constraint sets that admit no tendon force or
cannot hold zero joint torque strictly inside ``C F``. Gradients: envelope theorem through each LP.

The public :func:`ftm_jax.metrics.front.peak_forces`, ``force_index`` and ``acceleration_radius`` take
``constraints=(A, b)`` and come here; so does a :class:`~ftm_jax.metrics.spec.FingerSpec` with
constraints in ``assess`` and the maps.

References:
  Li et al. 2024, eqs. 14, 17, 19, 20. Graettinger, Krogh, "The acceleration radius", IEEE J. Robot.
  Autom. 4(1), 1988. Boyd, Vandenberghe, "Convex Optimization", Sec. 5.2 (LP duality).
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

from ftm_jax import cache
from ftm_jax.geometry import linalg
from ftm_jax.geometry import lp as lpm
from ftm_jax.geometry import rays
from ftm_jax.metrics import dynamic, force

RADIUS_DIRECTIONS = rays.RADIUS_DIRECTIONS
RADIUS_REFINE = rays.RADIUS_REFINE
#: Tendon forces ``F = {f : A f <= b, f_min <= f <= f_max}``: a
#: :class:`~ftm_jax.geometry.rays.BoxedPolytope` with ``lower = f_min``, ``upper = f_max``.
TendonPolytope = rays.BoxedPolytope
#: ``R(P_acc)`` from the LP path: a :class:`~ftm_jax.geometry.rays.ImageRadius`.
RadiusLP = rays.ImageRadius


class PeakForcesLP(NamedTuple):
  """Peak forces from the LP path.

  Attributes:
    forces: (r, *batch) peak force along each direction (N); 0 where not ``hit``.
    hit: (r, *batch) the LP is optimal and the ray meets P (as ``peak_forces(..., with_hit=True)``).
    converged: (r, *batch) the LP finished: optimal, or the miss is certified (infeasible).
    residual: (r, *batch) largest relative residual (primal, dual, gap) of the LP.
  """
  forces: jnp.ndarray
  hit: jnp.ndarray
  converged: jnp.ndarray
  residual: jnp.ndarray


class ConstraintCheck(NamedTuple):
  """Result of :func:`check_constraints` (plain Python values, float64).

  Attributes:
    status: ``"ok"``, ``"empty"`` (no tendon force satisfies the constraints), ``"no_hold"`` (zero
      joint torque is not strictly inside ``C F``) or ``"undecided"`` (the LPs did not converge).
    margin: the smallest ray length from the origin along ``+-e_i`` in ``C F`` (N m): ``C F``
      contains the cross-polytope of this radius (0 unless status is "ok").
    force: a tendon force in F (None if empty or undecided).
  """
  status: str
  margin: float
  force: np.ndarray | None


def tendon_polytope(num_tendons: int, f_min, f_max, constraints=None) -> TendonPolytope:
  """The :class:`TendonPolytope` of box limits and optional shared-actuator rows ``(A, b)``.

  Args:
    num_tendons: n.
    f_min: scalar or (n,) lower tendon forces.
    f_max: scalar or (n,) upper tendon forces.
    constraints: None (the box) or ``(A, b)`` with A (k, n) and b (k,): ``A f <= b``.

  Returns:
    The polytope, arrays in the default float dtype.
  """
  f_min = jnp.broadcast_to(linalg.as_float(f_min), (num_tendons,))
  f_max = jnp.broadcast_to(linalg.as_float(f_max), (num_tendons,))
  if constraints is None:
    a, b = jnp.zeros((0, num_tendons), f_min.dtype), jnp.zeros((0,), f_min.dtype)
  else:
    a, b = constraints
    a, b = linalg.as_float(a), linalg.as_float(b)
    chex.assert_rank([a, b], [2, 1])
    chex.assert_shape(a, (b.shape[0], num_tendons))
  return TendonPolytope(a, b, f_min, f_max)


def peak_forces_batched(jac, coupling, limits: TendonPolytope, directions, *,
                        model: str = "projection", bias=None,
                        iterations: int = lpm.DEFAULT_ITERATIONS, tol=None) -> PeakForcesLP:
  """Peak fingertip forces along each direction for general tendon limits (eq. 17 by LP), for a
  trailing batch: jac (3, m, *batch), bias (m, *batch) or None, directions (r, 3) or (r, 3, *batch).

  ``z_i = max{z >= 0 : z d_i in P}`` with ``P = J^{+T} (C F - bias)`` (eq. 14) or
  ``{x : J^T x in C F - bias}`` (equilibrium). On box limits (``k = 0``) this equals the exact path
  to the LP tolerance.

  Returns:
    A :class:`PeakForcesLP` with (r, *batch) fields.

  References:
    Li et al. 2024, eqs. 14 and 17.
  """
  dtype = jac.dtype
  limits = rays.cast(limits, dtype)
  nb = jac.ndim - 2
  directions = jnp.asarray(directions, dtype)
  c = jnp.asarray(coupling, dtype)
  if model == "projection":
    qt, rr, ok = linalg.thin_qr(jac)
    gen = linalg.matmul(qt, c)  # Q^T C (3, n, *batch)
    offset = -linalg.matvec(qt, bias) if bias is not None else jnp.zeros((3,) + jac.shape[2:], dtype)
    dirs = linalg.transpose(linalg.matmul(directions, linalg.transpose(rr)))  # columns R d_i
    sol = rays.shoot(dirs, gen, offset, limits, iterations=iterations, tol=tol,
                     vscale=linalg.norm_leading(linalg.norm_leading(jac)))
    hit = sol.hit & ok[None]
  elif model == "equilibrium":
    jtd = linalg.transpose(linalg.matmul(directions, jac))  # (m, r, *batch): J^T d_i
    offset = -bias if bias is not None else jnp.zeros((c.shape[0],), dtype)
    tr = linalg.sum_leading(linalg.sum_leading(jac * jac))  # tr(J J^T)
    sol = rays.shoot(jtd, linalg.pad_batch(c, 2, nb), linalg.pad_batch(offset, 1, nb), limits,
                     iterations=iterations, tol=tol, vscale=jnp.sqrt(tr))
    # as the exact path: J^T d = 0 to working precision (|J^T d|^2 <= 10 eps tr(J J^T)/3) is a
    # direction P does not bound
    d2 = linalg.sum_leading(linalg.transpose(directions) ** 2)
    d2 = linalg.pad_batch(d2, 1, nb) if directions.ndim == 2 else d2
    eps = jnp.finfo(dtype).eps
    hit = sol.hit & (linalg.sum_leading(jtd * jtd) > 10.0 * eps * (tr[None] / 3.0) * d2)
  else:
    raise ValueError(f"model must be one of {force.MODELS}, got {model!r}")
  return PeakForcesLP(jnp.where(hit, sol.length, 0.0), hit, sol.converged, sol.residual)


def acceleration_radius_batched(jac, mass, coupling, limits: TendonPolytope, *, bias=None,
                                directions=None, refine: int = RADIUS_REFINE,
                                iterations: int = lpm.DEFAULT_ITERATIONS, tol=None) -> RadiusLP:
  """``R(P_acc)`` for general tendon limits, ``P_acc = J M^{-1} (C F - bias)`` (eqs. 19-20), by ray
  shooting (:func:`ftm_jax.geometry.rays.image_radius`), for a trailing batch: jac (3, m, *batch),
  mass (m, m, *batch), bias (m, *batch) or None.

  Args:
    directions: (K, 3) unit ray directions surrounding the origin (default: 24 on a Fibonacci
      sphere; covering angle theta gives ``R <= R_lp <= R / cos(theta)``).
    refine: extra rounds of rays along the supporting normals found.
    iterations: fixed interior-point iterations per ray LP.
    tol: LP tolerance.

  Returns:
    A :class:`RadiusLP`.

  References:
    Li et al. 2024, eqs. 19-20; Graettinger and Krogh 1988.
  """
  dtype = jac.dtype
  c = jnp.asarray(coupling, dtype)
  jm = dynamic.acceleration_map(jac, mass)  # (3, m, *batch)
  offset = -linalg.matvec(jm, bias) if bias is not None else jnp.zeros((3,) + jac.shape[2:], dtype)
  return rays.image_radius(linalg.matmul(jm, c), offset, rays.cast(limits, dtype),
                           directions=directions, refine=refine, iterations=iterations, tol=tol)


def _check_program(m: int, n: int, k: int, iterations: int):
  def run(coupling, f_min, f_max, a, b):
    limits = TendonPolytope(a, b, f_min, f_max)
    # 1. F non-empty: min 0 s.t. A f + s = b, box
    feas = lpm.solve(rays.slack_program(limits, jnp.zeros((n + k,), coupling.dtype)),
                     iterations=iterations)
    # 2. rays along +-e_i in C F: all positive <=> 0 in int(C F)
    e = jnp.concatenate([jnp.eye(m), -jnp.eye(m)], axis=1)  # (m, 2m)
    bound = linalg.norm_leading(coupling) @ rays.magnitude(limits)
    sol = rays.shoot(e, coupling, jnp.zeros((m,)), limits, iterations=iterations)
    return (feas.status, feas.x[:n], jnp.where(sol.hit, sol.length, 0.0), sol.converged, sol.hit,
            bound)
  return cache.program(("metrics.lp_path.check_constraints", m, n, k, iterations),
                       lambda: jax.jit(run))


def check_constraints(coupling, f_min, f_max, a, b, *, iterations: int = 100) -> ConstraintCheck:
  """Check, in float64 with this module's own LP, that a constraint set is usable for a finger.

  ``F = {f : A f <= b, f_min <= f <= f_max}`` must hold a tendon force, and zero joint torque must
  lie strictly inside ``C F`` (the finger can hold itself and resist any small torque): every ray
  from the origin along ``+-e_i`` in R^m has positive length in ``C F``, i.e. ``C F`` contains a
  cross-polytope around 0.

  Args:
    coupling: (m, n) coupling matrix.
    f_min: (n,) lower tendon forces.
    f_max: (n,) upper tendon forces.
    a: (k, n) constraint matrix.
    b: (k,) right-hand side.
    iterations: fixed interior-point iterations (generous: this runs once per specification).

  Returns:
    A :class:`ConstraintCheck`.
  """
  coupling = np.asarray(coupling, np.float64)
  m, n = coupling.shape
  a = np.asarray(a, np.float64).reshape(-1, n)
  k = a.shape[0]
  with jax.enable_x64(True):
    args = [jnp.asarray(np.broadcast_to(np.asarray(v, np.float64), shape), jnp.float64)
            for v, shape in ((coupling, (m, n)), (f_min, (n,)), (f_max, (n,)), (a, (k, n)),
                             (b, (k,)))]
    status, f, z, conv, hit, bound = (np.asarray(v) for v in
                                      _check_program(m, n, k, int(iterations))(*args))
  if int(status) == lpm.INFEASIBLE:
    return ConstraintCheck("empty", 0.0, None)
  if int(status) != lpm.OPTIMAL:
    return ConstraintCheck("undecided", 0.0, None)
  if not conv.all():
    return ConstraintCheck("undecided", 0.0, f)
  margin = float(z.min())
  if not hit.all() or margin <= 1e-9 * float(bound):
    return ConstraintCheck("no_hold", max(margin, 0.0), f)
  return ConstraintCheck("ok", margin, f)
