"""General tendon-force constraints: the LP path beside the exact zonotope path.

With box limits ``f_min <= f <= f_max`` the force and acceleration sets are zonotopes and
:mod:`ftm_jax.metrics.force` / :mod:`ftm_jax.metrics.dynamic` compute them exactly. Shared actuators
break the box: one motor driving an antagonistic pair, a differential, a power budget ``sum f <= F``.
The tendon forces then lie in a general H-polytope (:class:`TendonPolytope`)::

    F = {f : A f <= b,  f_min <= f <= f_max}

whose images have no closed-form facets. Every metric is then a small linear program, solved by the
fixed-iteration interior-point method of :mod:`ftm_jax.geometry.lp` (jit/vmap friendly, one program
for a whole batch). Variables ``x = (z, f, s)``: the ray length z, the tendon forces f and the slacks
``s = b - A f >= 0``.

* Peak force along d (eq. 17), ``model="projection"`` (eq. 14, ``P = J^{+T} (C F - bias)``)::

      max z  s.t.  z R d = Q^T (C f - bias),  A f + s = b,  f_min <= f <= f_max,  0 <= z,  0 <= s

  with ``J^T = Q R`` (the exact path's form: error ~cond(J) eps instead of cond(J)^2 eps);
  ``model="equilibrium"`` (``P = {x : J^T x in C F - bias}``): ``z J^T d = C f - bias``.
* Ray length in ``P_acc = J M^{-1} (C F - bias)`` along a unit u: ``z u = J M^{-1} (C f - bias)``.
* DMI radius ``R(P_acc)`` (eq. 20, the largest origin-centred ball in P_acc). The facets of a
  projected H-polytope are not available in closed form, and ``max r s.t. ball(r) in P_acc`` is not
  an LP for a polytope given as a projection. R is computed from ray shooting instead: ``rho(u)``,
  the exit distance along a unit u, is one LP, and ``rho(u) >= R`` for every u. The dual of the ray
  LP is ``min {h(a) : a.u = 1}`` (h the support function of P_acc), so its optimal dual a is a
  supporting normal of P_acc at the exit point, at distance ``s(u) = rho(u) (a.u)/|a|`` from the
  origin. Rays are shot along a fixed direction set U (:func:`sphere_directions`, default 24), then
  ``refine`` (default 2) more rounds in which every ray restarts along the unit normal of the
  supporting plane its previous LP found (a local search from each of the 24 starts), and
  ``R_lp = max(0, min rho)`` over all of them. With theta the covering angle of U (every unit vector
  lies within theta of some u in U, :func:`covering_angle`)::

      R  <=  R_lp  <=  min_{u in U} rho(u)  <=  R / cos(theta)        (theta < 90 degrees)

  Proof of the last step: if ``a*`` is the unit normal of the facet nearest the origin
  (``h(a*) = R``) and u in U makes an angle ``phi <= theta`` with it, the ray along u leaves the
  half-space ``a*.x <= R`` at ``R / cos(phi)``. So ``R in [R_lp cos(theta), R_lp]`` whatever the
  refinement does. (The minimum of the support function over U, ``min_U h(u)``, would only satisfy
  ``R <= min_U h(u) <= R cos(theta) + R_c sin(theta)`` with R_c the largest |x| in P_acc, by
  ``h(cos(phi) a* + sin(phi) v) <= cos(phi) R + sin(phi) R_c``: first order in theta and unbounded
  relative to R for a flat P_acc, which is why rays are shot.) The refinement makes ``R_lp`` exact
  when one of the local searches reaches the nearest facet: the foot point ``R a*`` of the nearest
  facet lies in that facet, so the ray along its normal meets it there and ``rho = R``. It is a
  local search, NOT a guarantee: a search can stop at a facet whose own foot point lies in it
  (``rho(a) = h(a) > R``). Measured (float64, box limits, random 4-joint 8-tendon fingers, a fifth
  of them with cond(J) = 1e3, half with a bias): with 16 starts and 2 rounds 1 case in 1,000 stopped
  at a facet 0.2 % farther than the nearest (three facets within 0.2 % of each other); with 24
  starts and 2 rounds none of 1,000 differed from the exact zonotope R by more than 1e-10
  (tests/metrics/test_general_limits.py checks 1,000 box cases and general polytopes against an
  enumeration oracle). The a-priori bound for the default set is ``theta = 32.0 deg``,
  ``1/cos(theta) = 1.18``: what is guaranteed without the refinement.

Infeasible inputs: a ray that misses P (the LP is certified infeasible) gives force 0 with
``hit = False`` and ``converged = True``; a ray LP that did not converge in the fixed iterations gives
force 0, ``hit = False`` and ``converged = False``. A certified miss in the radius proves the origin
is outside P_acc, so R = 0 (converged); any other non-converged ray makes R = 0 with
``converged = False``. Nothing returns NaN. :func:`check_constraints` (used by
:class:`~ftm_jax.metrics.spec.FingerSpec`) rejects a constraint set that admits no tendon force, or
that cannot hold zero joint torque strictly inside ``C F``, before any of this runs.

Gradients: the optimal value of each LP is differentiated by the envelope theorem (implicit
differentiation of the KKT conditions, :mod:`ftm_jax.geometry.lp`); the ray directions chosen by the
refinement are held fixed (they come from dual solutions, which carry no gradient). At the foot
point that is the derivative of R wherever one facet is nearest (``d rho(a*) = dh(a*)``).

Dispatch: the public :func:`ftm_jax.peak_forces`, :func:`ftm_jax.force_index` and
:func:`ftm_jax.acceleration_radius` take ``constraints=(A, b)`` and call the functions here;
:class:`~ftm_jax.metrics.spec.FingerSpec` takes ``constraints=(A, b)`` and
:func:`ftm_jax.metrics.assess` / ``assess_batch`` / the map builder then use this path. Without
constraints nothing changes: the exact path runs.

References:
  Li et al. 2024, eqs. 14, 17, 19, 20. Graettinger, Krogh, "The acceleration radius", IEEE J. Robot.
  Autom. 4(1), 1988. Boyd, Vandenberghe, "Convex Optimization", Sec. 5.2 (LP duality).
"""

from __future__ import annotations

import functools
import itertools
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

from ftm_jax.geometry import linalg
from ftm_jax.geometry import lp as lpm
from ftm_jax.metrics import dynamic, force

#: Size of the default direction set of :func:`acceleration_radius_general` (Fibonacci sphere).
RADIUS_DIRECTIONS = 24
#: Extra rounds of the local search, every ray restarted along its LP's supporting normal (module doc).
RADIUS_REFINE = 2


class TendonPolytope(NamedTuple):
  """Tendon forces ``F = {f : A f <= b, f_min <= f <= f_max}`` (n tendons, k shared-actuator rows).

  Attributes:
    a: (k, n) constraint matrix A (k may be 0: the box).
    b: (k,) right-hand side b (N for force budgets).
    f_min: (n,) lower tendon forces (N).
    f_max: (n,) upper tendon forces (N).
  """
  a: jnp.ndarray
  b: jnp.ndarray
  f_min: jnp.ndarray
  f_max: jnp.ndarray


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


class RadiusLP(NamedTuple):
  """``R(P_acc)`` from the LP path.

  Attributes:
    radius: (*batch) ``R_lp`` (m/s^2), the shortest ray shot: ``R <= R_lp <= R / cos(theta)``; 0
      where the origin is outside P_acc (a ray certified to miss) or where not converged.
    converged: (*batch) every ray LP finished (or one certified a miss: then R = 0 exactly).
    plane: (*batch) distance of the nearest supporting plane found (from the LP duals): equals R
      when the refinement found the nearest facet; only as accurate as the duals (a diagnostic).
    residual: (*batch) largest relative LP residual over the rays.
  """
  radius: jnp.ndarray
  converged: jnp.ndarray
  plane: jnp.ndarray
  residual: jnp.ndarray


class IndexLP(NamedTuple):
  """A scalar metric with its convergence flag.

  Attributes:
    value: (*batch) the metric.
    converged: (*batch) every LP behind it finished.
  """
  value: jnp.ndarray
  converged: jnp.ndarray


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


def covering_angle(directions) -> float:
  """Covering angle theta of a unit direction set: every unit vector is within theta of one of them.

  The points of the sphere farthest from the set are the vertices of its spherical Voronoi diagram,
  i.e. the circumcentres of its spherical Delaunay triangles, which are the facets of the convex
  hull of the set: theta is the largest ``arccos(h)`` over hull facets ``{x : a.x = h}`` (|a| = 1).
  Brute force over all triples (O(k^4) work): meant for sets of up to a few hundred directions.

  Args:
    directions: (k, 3) directions (normalised here).

  Returns:
    theta in radians (pi/2 or more if the set does not surround the origin).
  """
  p = np.asarray(directions, np.float64)
  p = p / np.linalg.norm(p, axis=1, keepdims=True)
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


# ------------------------------------------------------------------------------------ LP builders

def _limits_for(limits: TendonPolytope, dtype) -> TendonPolytope:
  return TendonPolytope(*(jnp.asarray(v, dtype) for v in limits))


def _force_abs(limits: TendonPolytope):
  return jnp.maximum(jnp.abs(limits.f_min), jnp.abs(limits.f_max))


def _norm0(v):
  """Euclidean norm over the leading axis."""
  return jnp.sqrt(linalg.sum_leading(v * v))


def ray_program(dirs, gen, offset, limits: TendonPolytope, z_cap) -> lpm.LinearProgram:
  """The ray LP ``max z s.t. z dirs = gen f + offset, f in F`` as a :class:`~ftm_jax.geometry.lp.
  LinearProgram` over ``x = (z, f, s)`` (minimising -z).

  Args:
    dirs: (p, r, *batch) the ray direction of each of r LPs, in the p-dimensional row space.
    gen: (p, n, *batch) the linear map of the tendon forces.
    offset: (p, *batch) the constant term.
    limits: the tendon polytope (unbatched).
    z_cap: (r, *batch) an upper bound on z that is never binding for a bounded ray (the LP needs
      finite bounds; see :func:`peak_forces_general_batched`).

  Returns:
    The LP with trailing batch ``(r, *batch)``: N = 1 + n + k variables, M = p + k rows.
  """
  dtype = dirs.dtype
  p, r = dirs.shape[:2]
  n = gen.shape[1]
  k = limits.a.shape[0]
  batch = jnp.broadcast_shapes(dirs.shape[2:], gen.shape[2:], offset.shape[1:], z_cap.shape[1:])
  full = (r,) + batch
  nb = len(full)
  bc = lambda v, core: jnp.broadcast_to(linalg.pad_batch(v, core, nb), v.shape[:core] + full)
  gen_r = jnp.expand_dims(gen, 2)  # (p, n, 1, *batch)
  off_r = jnp.expand_dims(offset, 1)
  top = jnp.concatenate([bc(dirs[:, None], 2), -bc(gen_r, 2), jnp.zeros((p, k) + full, dtype)],
                        axis=1)
  bottom = jnp.concatenate([jnp.zeros((k, 1) + full, dtype), bc(limits.a, 2),
                            bc(jnp.eye(k, dtype=dtype), 2)], axis=1)
  a = jnp.concatenate([top, bottom], axis=0)
  b = jnp.concatenate([bc(off_r, 1), bc(limits.b, 1)], axis=0)
  eps = jnp.finfo(dtype).eps
  fabs = _force_abs(limits)
  lo_af = jnp.minimum(limits.a * limits.f_min[None], limits.a * limits.f_max[None])
  s_true = limits.b - (jnp.sum(lo_af, axis=1) if k else jnp.zeros((0,), dtype))
  s_scale = jnp.abs(limits.b) + (jnp.abs(limits.a) @ fabs if k else jnp.zeros((0,), dtype))
  s_cap = 2.0 * jnp.maximum(s_true, 0.0) + jnp.sqrt(eps) * s_scale + jnp.sqrt(jnp.finfo(dtype).tiny)
  c = jnp.zeros((1 + n + k,), dtype).at[0].set(-1.0)
  lower = jnp.concatenate([jnp.zeros((1,), dtype), limits.f_min, jnp.zeros((k,), dtype)])
  upper_static = jnp.concatenate([limits.f_max, s_cap])
  upper = jnp.concatenate([bc(z_cap, 0)[None], bc(upper_static, 1)], axis=0)
  return lpm.LinearProgram(c=bc(c, 1), a=a, b=b, lower=bc(lower, 1), upper=upper)


def ray_cap(dirs, gen, offset, limits: TendonPolytope, vscale=None):
  """A finite upper bound on the ray length for :func:`ray_program`, 2x a valid bound.

  ``z v = G f + o`` gives ``z = v.(G f + o)/|v|^2 <= max_{f in box} v.(G f + o)/|v|^2`` (closed form,
  and tight on box limits), so the bound never binds for a bounded ray; being tight, it also
  scales the LP's z column well (the LP's absolute tolerance on ``z / z_cap`` is then a relative one
  on z). A floor ``sqrt(eps) |G| |f|_max / |v|`` keeps it positive; ``|v|`` is floored at
  ``eps vscale``, and a solution near such a huge cap is reported as unbounded.

  Args:
    dirs: (p, r, *batch) ray directions v.
    gen: (p, n, *batch) G.
    offset: (p, *batch) o.
    limits: the tendon polytope (its box is used).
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
  lo = linalg.pad_batch(limits.f_min, 1, nb + 1)
  hi = linalg.pad_batch(limits.f_max, 1, nb + 1)
  top = linalg.sum_leading(jnp.maximum(w * lo, w * hi)) + linalg.sum_leading(
      jnp.expand_dims(offset, 1) * dirs)
  bound = linalg.sum_leading(_norm0(gen_r) * linalg.pad_batch(_force_abs(limits), 1, nb + 1)) \
      + _norm0(jnp.expand_dims(offset, 1))
  norm = jnp.sqrt(vv)
  scale = jnp.maximum(bound, tiny)
  vmin = jnp.maximum(eps * (1.0 if vscale is None else vscale), tiny)
  safe = jnp.maximum(norm, vmin)
  return (2.0 * jnp.maximum(top, 0.0) / (safe * safe) + jnp.sqrt(eps) * scale / safe + tiny)


def _ray_solve(dirs, gen, offset, limits, iterations, tol, vscale=None):
  """Solve ray LPs; returns (z, hit, converged, residual, y_rows (p, r, *batch), sol)."""
  prog = ray_program(dirs, gen, offset, limits, ray_cap(dirs, gen, offset, limits, vscale))
  sol = lpm.solve(prog, iterations=iterations, tol=tol)
  z = -sol.value
  bounded = sol.x[0] < 0.75 * prog.upper[0]
  hit = sol.optimal & bounded
  return z, hit, sol.converged, sol.residual, sol.y[:dirs.shape[0]], sol


def peak_forces_general_batched(jac, coupling, limits: TendonPolytope, directions, *,
                                model: str = "projection", bias=None,
                                iterations: int = lpm.DEFAULT_ITERATIONS, tol=None) -> PeakForcesLP:
  """:func:`peak_forces_general` for a trailing batch: jac (3, m, *batch), bias (m, *batch) or None,
  directions (r, 3) or (r, 3, *batch).

  Returns:
    A :class:`PeakForcesLP` with (r, *batch) fields.
  """
  dtype = jac.dtype
  limits = _limits_for(limits, dtype)
  nb = jac.ndim - 2
  directions = jnp.asarray(directions, dtype)
  c = jnp.asarray(coupling, dtype)
  if model == "projection":
    qt, rr, ok = force._thin_qr(jac)
    gen = linalg.matmul(qt, c)  # Q^T C (3, n, *batch)
    offset = -linalg.matvec(qt, bias) if bias is not None else jnp.zeros((3,) + jac.shape[2:], dtype)
    rd = linalg.matmul(directions, linalg.transpose(rr))  # rows R d_i: (r, 3, *batch)
    dirs = linalg.transpose(rd)
    scale = _norm0(_norm0(jac))
    z, hit, conv, res, _, _ = _ray_solve(dirs, gen, offset, limits, iterations, tol, scale)
    hit = hit & ok[None]
  elif model == "equilibrium":
    jtd = linalg.transpose(linalg.matmul(directions, jac))  # (m, r, *batch): J^T d_i
    offset = -bias if bias is not None else jnp.zeros((c.shape[0],), dtype)
    tr = linalg.sum_leading(linalg.sum_leading(jac * jac))  # tr(J J^T)
    z, hit, conv, res, _, _ = _ray_solve(jtd, linalg.pad_batch(c, 2, nb),
                                         linalg.pad_batch(offset, 1, nb), limits, iterations, tol,
                                         jnp.sqrt(tr))
    # as the exact path: J^T d = 0 to working precision (|J^T d|^2 <= 10 eps tr(J J^T)/3) is a
    # direction P does not bound
    d2 = linalg.pad_batch(linalg.sum_leading(linalg.transpose(directions) ** 2), 1, nb) \
        if directions.ndim == 2 else linalg.sum_leading(linalg.transpose(directions) ** 2)
    eps = jnp.finfo(dtype).eps
    hit = hit & (linalg.sum_leading(jtd * jtd) > 10.0 * eps * (tr[None] / 3.0) * d2)
  else:
    raise ValueError(f"model must be one of {force.MODELS}, got {model!r}")
  return PeakForcesLP(jnp.where(hit, z, 0.0), hit, conv, res)


def peak_forces_general(jac, coupling, limits: TendonPolytope, directions, *,
                        model: str = "projection", bias=None,
                        iterations: int = lpm.DEFAULT_ITERATIONS, tol=None) -> PeakForcesLP:
  """Peak fingertip force along each direction for general tendon limits (eq. 17 by LP).

  ``z_i = max{z >= 0 : z d_i in P}`` with ``P = J^{+T} (C F - bias)`` (eq. 14) or
  ``{x : J^T x in C F - bias}`` (equilibrium), ``F`` the :class:`TendonPolytope`. On box limits
  (``k = 0``) this equals :func:`ftm_jax.peak_forces` to the LP tolerance.

  Args:
    jac: (3, m) translational fingertip Jacobian.
    coupling: (m, n) coupling matrix (metres).
    limits: the tendon polytope F.
    directions: (r, 3) unit directions.
    model: ``"projection"`` (default) or ``"equilibrium"``.
    bias: optional (m,) joint-torque bias.
    iterations: fixed interior-point iterations.
    tol: LP tolerance (default :func:`ftm_jax.geometry.lp.default_tol`).

  Returns:
    A :class:`PeakForcesLP`: forces (r,), hit, converged and the LP residual beside them.

  References:
    Li et al. 2024, eqs. 14 and 17.
  """
  jac, coupling, directions = linalg.as_float(jac), linalg.as_float(coupling), linalg.as_float(directions)
  force._check(jac, coupling, directions)
  chex.assert_equal(limits.f_min.shape[-1], coupling.shape[1])
  if bias is not None:
    bias = linalg.as_float(bias)
    chex.assert_shape(bias, (jac.shape[1],))
  return peak_forces_general_batched(jac, coupling, limits, directions, model=model, bias=bias,
                                     iterations=iterations, tol=tol)


def force_index_general(jac, coupling, limits: TendonPolytope, directions, weights, *,
                        model: str = "projection", bias=None,
                        iterations: int = lpm.DEFAULT_ITERATIONS, tol=None) -> IndexLP:
  """Force Index (eq. 17) for general tendon limits; see :func:`peak_forces_general`.

  Returns:
    ``IndexLP(value, converged)``: FI in newtons (missed directions contribute 0) and whether every
    direction's LP finished.
  """
  weights = linalg.as_float(weights)
  chex.assert_rank(weights, 1)
  chex.assert_equal(weights.shape[0], jnp.shape(directions)[0])
  pf = peak_forces_general(jac, coupling, limits, directions, model=model, bias=bias,
                           iterations=iterations, tol=tol)
  return IndexLP(force.weighted_mean(pf.forces, weights), jnp.all(pf.converged))


def _fold(op, x):
  """Reduce the leading axis with a chain of elementwise ``op`` (no XLA reduce; see linalg)."""
  out = x[0]
  for i in range(1, x.shape[0]):
    out = op(out, x[i])
  return out


def acceleration_radius_general_batched(jac, mass, coupling, limits: TendonPolytope, *, bias=None,
                                        directions=None, refine: int = RADIUS_REFINE,
                                        iterations: int = lpm.DEFAULT_ITERATIONS,
                                        tol=None) -> RadiusLP:
  """:func:`acceleration_radius_general` for a trailing batch: jac (3, m, *batch), mass
  (m, m, *batch), bias (m, *batch) or None."""
  dtype = jac.dtype
  limits = _limits_for(limits, dtype)
  nb = jac.ndim - 2
  u = jnp.asarray(sphere_directions() if directions is None else directions, dtype)  # (K, 3)
  c = jnp.asarray(coupling, dtype)
  jm = dynamic.acceleration_map(jac, mass)  # (3, m, *batch)
  gen = linalg.matmul(jm, c)  # (3, n, *batch)
  offset = -linalg.matvec(jm, bias) if bias is not None else jnp.zeros((3,) + jac.shape[2:], dtype)
  inf = jnp.asarray(jnp.inf, dtype)

  def shoot(dirs):  # dirs (3, K, *batch) unit
    z, hit, conv, res, y, sol = _ray_solve(dirs, gen, offset, limits, iterations, tol)
    ny = _norm0(y)
    yu = linalg.sum_leading(y * dirs)
    safe = jnp.where(ny > 0, ny, 1.0)
    plane = jnp.minimum(jnp.where(ny > 0, z * jnp.abs(yu) / safe, z), z)  # h(a)/|a| <= z
    sign = jnp.where(yu > 0, 1.0, -1.0)
    normal = sign[None] * y / safe[None]  # unit a with a.u > 0
    normal = jnp.where((ny > 0)[None], normal, dirs)
    return plane, z, normal, hit, conv, res, sol.status == lpm.INFEASIBLE

  def one_round(_, carry):
    # every ray restarts along the unit normal of the supporting plane its last LP found (a local
    # search from each of the K starts): a ray along the normal of the facet nearest the origin
    # meets it at its foot point, ``rho = R``
    dirs, ray_min, best, all_conv, any_miss, worst = carry
    plane, z, normal, hit, conv, res, miss = shoot(dirs)
    ray_min = jnp.minimum(ray_min, _fold(jnp.minimum, jnp.where(hit, z, inf)))
    best = jnp.minimum(best, _fold(jnp.minimum, jnp.where(hit, plane, inf)))
    all_conv = all_conv & _fold(jnp.logical_and, conv)
    any_miss = any_miss | _fold(jnp.logical_or, miss)
    worst = jnp.maximum(worst, _fold(jnp.maximum, res))
    dirs = jnp.where(hit[None], normal, dirs)
    return dirs, ray_min, best, all_conv, any_miss, worst

  bshape = jac.shape[2:]
  dirs = jnp.broadcast_to(u.T.reshape(u.T.shape + (1,) * nb), u.T.shape + bshape)
  carry = (dirs, jnp.full(bshape, inf), jnp.full(bshape, inf), jnp.ones(bshape, bool),
           jnp.zeros(bshape, bool), jnp.zeros(bshape, dtype))
  _, ray_min, best, all_conv, any_miss, worst = jax.lax.fori_loop(0, 1 + int(refine), one_round,
                                                                  carry)
  converged = all_conv | any_miss
  good = all_conv & ~any_miss & jnp.isfinite(ray_min)
  radius = jnp.where(good, jnp.maximum(ray_min, 0.0), 0.0)
  plane = jnp.where(good, jnp.maximum(best, 0.0), 0.0)
  return RadiusLP(radius, converged, plane, worst)


def acceleration_radius_general(jac, mass, coupling, limits: TendonPolytope, *, bias=None,
                                directions=None, refine: int = RADIUS_REFINE,
                                iterations: int = lpm.DEFAULT_ITERATIONS, tol=None) -> RadiusLP:
  """``R(P_acc)`` for general tendon limits, ``P_acc = J M^{-1} (C F - bias)`` (eqs. 19-20), by ray
  shooting along a direction set (see the module doc for the method and its bound).

  Args:
    jac: (3, m) translational fingertip Jacobian.
    mass: (m, m) SPD mass matrix.
    coupling: (m, n) coupling matrix (metres).
    limits: the tendon polytope F.
    bias: optional (m,) joint-torque bias.
    directions: (K, 3) unit ray directions surrounding the origin; default
      ``sphere_directions(RADIUS_DIRECTIONS)``. Its :func:`covering_angle` theta gives
      ``R <= R_lp <= R / cos(theta)``.
    refine: extra rounds of K rays, each ray along the normal of the supporting plane its previous
      LP found (see the module doc).
    iterations: fixed interior-point iterations per ray LP.
    tol: LP tolerance.

  Returns:
    A :class:`RadiusLP`.

  References:
    Li et al. 2024, eqs. 19-20; Graettinger and Krogh 1988.
  """
  jac, mass, coupling, bias = dynamic.check_inputs(jac, mass, coupling, bias)
  return acceleration_radius_general_batched(jac, mass, coupling, limits, bias=bias,
                                             directions=directions, refine=refine,
                                             iterations=iterations, tol=tol)


def support_general(gen, offset, limits: TendonPolytope, normals, *,
                    iterations: int = lpm.DEFAULT_ITERATIONS, tol=None) -> IndexLP:
  """Support function ``h(a) = max {a.(G f + offset) : f in F}`` along each row of normals (r, p).

  Args:
    gen: (p, n) linear map G.
    offset: (p,) constant term.
    limits: the tendon polytope F.
    normals: (r, p) directions a.
    iterations: fixed interior-point iterations.
    tol: LP tolerance.

  Returns:
    ``IndexLP(value (r,), converged (r,))``; value 0 where not optimal (F empty: converged True).
  """
  gen, offset, normals = linalg.as_float(gen), linalg.as_float(offset), linalg.as_float(normals)
  chex.assert_rank([gen, offset, normals], [2, 1, 2])
  dtype = gen.dtype
  limits = _limits_for(limits, dtype)
  k, n = limits.a.shape
  r = normals.shape[0]
  w = normals @ gen  # (r, n)
  cost = jnp.concatenate([-w, jnp.zeros((r, k), dtype)], axis=1).T  # (n + k, r)
  a = jnp.concatenate([limits.a, jnp.eye(k, dtype=dtype)], axis=1)  # (k, n + k)
  fabs = _force_abs(limits)
  lo_af = jnp.minimum(limits.a * limits.f_min[None], limits.a * limits.f_max[None])
  s_true = limits.b - jnp.sum(lo_af, axis=1)
  s_cap = (2.0 * jnp.maximum(s_true, 0.0) + jnp.sqrt(jnp.finfo(dtype).eps)
           * (jnp.abs(limits.b) + jnp.abs(limits.a) @ fabs) + jnp.sqrt(jnp.finfo(dtype).tiny))
  lower = jnp.concatenate([limits.f_min, jnp.zeros((k,), dtype)])
  upper = jnp.concatenate([limits.f_max, s_cap])
  bc = lambda v: jnp.broadcast_to(v[..., None], v.shape + (r,))
  sol = lpm.solve(lpm.LinearProgram(cost, bc(a), bc(limits.b), bc(lower), bc(upper)),
                  iterations=iterations, tol=tol)
  value = -sol.value + normals @ offset
  return IndexLP(jnp.where(sol.optimal, value, 0.0), sol.converged)


# ---------------------------------------------------------------------------- FingerSpec support

def assess_trailing(spec, jac, mass, bias, model):
  """FI, peak forces and ``R_lp`` of a finger with ``spec.constraints`` in the trailing-batch layout
  (jac (3, m, *batch)), for :func:`ftm_jax.metrics.composite.assess_batch`.

  Returns:
    ``(forces (r, *batch), hit (r, *batch), fi (*batch), radius (*batch))``; non-converged LPs give
    0 and ``hit = False`` (see :class:`PeakForcesLP`, :class:`RadiusLP`).
  """
  dt = jnp.result_type(float)
  c = jnp.asarray(spec.coupling, dt)
  a, b = spec.constraints
  limits = TendonPolytope(jnp.asarray(a, dt), jnp.asarray(b, dt),
                          jnp.broadcast_to(jnp.asarray(spec.f_min, dt), (c.shape[1],)),
                          jnp.broadcast_to(jnp.asarray(spec.f_max, dt), (c.shape[1],)))
  jac, mass = jnp.asarray(jac, dt), jnp.asarray(mass, dt)
  bias = None if bias is None else jnp.asarray(bias, dt)
  pf = peak_forces_general_batched(jac, c, limits, jnp.asarray(spec.directions, dt), model=model,
                                   bias=bias)
  fi = force.weighted_mean(pf.forces, spec.weights)
  rad = acceleration_radius_general_batched(jac, mass, c, limits, bias=bias)
  return pf.forces, pf.hit, fi, rad.radius


@functools.lru_cache(maxsize=None)
def _check_program(m: int, n: int, k: int, iterations: int):
  def run(coupling, f_min, f_max, a, b):
    limits = TendonPolytope(a, b, f_min, f_max)
    # 1. F non-empty: min 0 s.t. A f + s = b, box
    cost = jnp.zeros((n + k,), coupling.dtype)
    fabs = _force_abs(limits)
    lo_af = jnp.minimum(a * f_min[None], a * f_max[None])
    s_cap = (2.0 * jnp.maximum(b - jnp.sum(lo_af, axis=1), 0.0)
             + 1e-8 * (jnp.abs(b) + jnp.abs(a) @ fabs) + 1e-150)
    feas = lpm.solve(lpm.LinearProgram(cost, jnp.concatenate([a, jnp.eye(k)], axis=1), b,
                                       jnp.concatenate([f_min, jnp.zeros(k)]),
                                       jnp.concatenate([f_max, s_cap])), iterations=iterations)
    # 2. rays along +-e_i in C F: all positive <=> 0 in int(C F)
    e = jnp.concatenate([jnp.eye(m), -jnp.eye(m)], axis=1)  # (m, 2m)
    bound = _norm0(coupling) @ _force_abs(limits)
    z, hit, conv, _, _, _ = _ray_solve(e, coupling, jnp.zeros((m,)), limits, iterations, None)
    return feas.status, feas.x[:n], jnp.where(hit, z, 0.0), conv, hit, bound
  return jax.jit(run)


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
