"""Peak fingertip forces and the Force Index (paper Sec. III-B, eqs. 13-17).

Two fingertip-force sets are offered:

* ``model="projection"`` (the paper's eq. 14):
  ``P = J^{+T} P_tau = {J^{+T} (C f - bias) : f_min <= f <= f_max}``, a zonotope in R^3 whose facets
  come from pairs of its generators.
* ``model="equilibrium"``: ``P = {f : J^T f in P_tau}``, the forces that static balance at every joint
  allows (the set pycapacity's ``force_polytope`` approximates). The peak force along d is ray shooting
  in ``P_tau`` (R^m) along ``J^T d``; ``P_tau``'s facets do not depend on q.

For m = 3 and an invertible J the two coincide. The FMV half-space of eq. 15 never binds for a direction
with ``d0 . d >= 0``, which the finger specification enforces, so the peak force along d is ray shooting
in P itself.

References:
  Li, Ganguly, Figueredo, Haddadin, "The Fingertip Manipulability Assessment of Tendon-driven
  Multi-fingered Hands", IEEE RA-L 9(3), 2024, eqs. 13-17.
"""

from __future__ import annotations

import chex
import jax.numpy as jnp

from ftm_jax.geometry import linalg
from ftm_jax.geometry import zonotope as zt

MODELS = ("projection", "equilibrium")


def _thin_qr(jac: jnp.ndarray):
  """Unrolled thin QR ``J^T = Q R`` of a (3, m, *batch) J by Gram-Schmidt applied twice.

  Returns:
    ``(qt, r, ok)``: ``qt = Q^T`` (3, m, *batch) with orthonormal rows (a row is 0 where J has no
    component beyond the previous rows), ``r`` (3, 3, *batch) upper triangular, and ``ok`` (*batch)
    False where ``J J^T`` is singular to working precision
    (``det(J J^T) = det(R)^2 <= 10 eps (tr(J J^T)/3)^3``). Everything stays finite, with finite
    derivatives, also for rank-deficient J.
  """
  eps = jnp.finfo(jac.dtype).eps
  sq_norm = linalg.sum_leading(linalg.sum_leading(jac * jac))  # tr(J J^T)
  zero = jnp.zeros(jac.shape[2:], jac.dtype)
  q, r = [], [[zero] * 3 for _ in range(3)]  # row k of J = sum_j r[j][k] q_j
  for k in range(3):
    v = jac[k]
    coef = [zero] * k
    for _ in range(2):  # "twice is enough": Q orthonormal to working precision
      for j in range(k):
        c = linalg.sum_leading(q[j] * v)
        v = v - c * q[j]
        coef[j] = coef[j] + c
    n2 = linalg.sum_leading(v * v)
    pos = n2 > 100.0 * eps * eps * sq_norm  # more than rounding noise
    nrm = jnp.where(pos, jnp.sqrt(jnp.where(pos, n2, 1.0)), 0.0)
    q.append(jnp.where(pos, v, 0.0) / jnp.where(pos, nrm, 1.0))
    for j in range(k):
      r[j][k] = coef[j]
    r[k][k] = nrm
  det = (r[0][0] * r[1][1] * r[2][2]) ** 2
  ok = det > 10.0 * eps * (sq_norm / 3.0) ** 3
  return jnp.stack(q), jnp.stack([jnp.stack(row) for row in r]), ok


def pinv_transpose(jac: jnp.ndarray):
  """``J^{+T} = (J J^T)^{-1} J = R^{-1} Q^T`` for a full-row-rank (3, m, *batch) J, from
  ``J^T = Q R``.

  The QR route keeps the error at ~``cond(J) eps``; inverting ``J J^T`` would square the condition
  number (relative errors ~1e-7 at ``cond(J) = 1e5`` in float64).

  Args:
    jac: (3, m, *batch) translational Jacobian.

  Returns:
    ``(A, ok)``: A (3, m, *batch) with ``A^T = J^+``, and ``ok`` (*batch) False where ``J J^T`` is
    singular to working precision (``det(J J^T) <= 10 eps (tr(J J^T)/3)^3``); A is then finite but
    meaningless.
  """
  qt, r, ok = _thin_qr(jac)
  diag = [jnp.where(ok, r[k, k], 1.0) for k in range(3)]
  a2 = qt[2] / diag[2]  # back substitution for R A = Q^T
  a1 = (qt[1] - r[1, 2] * a2) / diag[1]
  a0 = (qt[0] - r[0, 1] * a1 - r[0, 2] * a2) / diag[0]
  return jnp.stack([a0, a1, a2]), ok


def _check(jac, coupling, directions):
  chex.assert_rank([jac, coupling, directions], [2, 2, 2])
  chex.assert_axis_dimension(jac, 0, 3)
  chex.assert_axis_dimension(directions, 1, 3)
  chex.assert_equal(jac.shape[1], coupling.shape[0])


def torque_facets(coupling, f_min, f_max) -> zt.HalfSpaces:
  """Facets of the (unbiased) torque zonotope ``P_tau = C [f_min, f_max]^n`` in R^m (eq. 13)."""
  return zt.facets(zt.box_zonotope(linalg.as_float(coupling), f_min, f_max))


def peak_forces_batched(jac, coupling, f_min, f_max, directions, *, model="projection", bias=None):
  """:func:`peak_forces` for a trailing batch: jac (3, m, *batch), bias (m, *batch) or None.

  Returns:
    ``(forces (r, *batch), hit (r, *batch))``.
  """
  if model == "projection":
    # P = J^{+T} P_tau = R^{-1} W with W = Q^T P_tau (J^T = Q R), and z d in P iff z (R d) in W.
    # Shooting along R d in W keeps the error at ~cond(J) eps; the facets of J^{+T} P_tau itself
    # (generators nearly parallel when J is near-singular) would lose ~cond(J)^2 eps.
    qt, r, ok = _thin_qr(jac)
    p_tau = zt.box_zonotope(coupling, f_min, f_max, bias)
    h = zt.facets(zt.linear_image(qt, p_tau))
    rays = zt.ray_lengths(h, linalg.matmul(directions, linalg.transpose(r)))  # rows R d_i
    hit = rays.hit & ok[None]
  elif model == "equilibrium":
    h = torque_facets(coupling, f_min, f_max)
    if bias is not None:
      h = zt.shift(h, -bias)
    u = linalg.matmul(directions, jac)  # (r, m, *batch): J^T d_i for every i
    rays = zt.ray_lengths(h, u)
    # Along a singular direction of J, J^T d = 0 and P does not bound the ray; rounding leaves a
    # tiny J^T d instead, which would give an astronomically large, finite force. Treat J^T d as 0
    # to working precision, per direction, with the projection model's criterion:
    # |J^T d|^2 <= 10 eps tr(J J^T)/3 |d|^2.
    eps = jnp.finfo(u.dtype).eps
    u2 = linalg.sum_leading(jnp.moveaxis(u * u, 1, 0))  # (r, *batch)
    d2 = directions[:, 0] ** 2 + directions[:, 1] ** 2 + directions[:, 2] ** 2
    d2 = linalg.pad_batch(d2, 1, u2.ndim - 1)
    tr = linalg.sum_leading(linalg.sum_leading(jac * jac))  # (*batch)
    hit = rays.hit & (u2 > 10.0 * eps * (tr[None] / 3.0) * d2)
  else:
    raise ValueError(f"model must be one of {MODELS}, got {model!r}")
  return jnp.where(hit, rays.length, 0.0), hit


def peak_forces(jac, coupling, f_min, f_max, directions, *, model: str = "projection", bias=None,
                with_hit: bool = False, constraints=None):
  """Peak fingertip force along each direction (the ``max(z)`` of eq. 17).

  ``z_i = max{z >= 0 : z d_i in P}`` with ``P = J^{+T} (C [f_min, f_max]^n - bias)`` (eq. 14,
  ``model="projection"``) or ``P = {f : J^T f in C [f_min, f_max]^n - bias}`` (``"equilibrium"``).
  Computed exactly from the zonotope's facets: ``z_i = min_{a.d_i > 0} h(a) / (a.d_i)``.

  Defined values: where J is singular to working precision (projection model: ``J^+`` is undefined),
  where the ray misses P (origin outside P, e.g. under a large bias), or where P does not bound the ray
  (equilibrium model along a direction with ``J^T d = 0`` to working precision,
  ``|J^T d|^2 <= 10 eps tr(J J^T)/3``), the force is 0 and ``hit`` is False.

  Args:
    jac: (3, m) translational fingertip Jacobian.
    coupling: (m, n) coupling matrix C, moment arms in metres.
    f_min: scalar or (n,) minimal tendon forces (N).
    f_max: scalar or (n,) maximal tendon forces (N).
    directions: (r, 3) unit directions D, ``D[0]`` the FMV.
    model: ``"projection"`` (eq. 14, default) or ``"equilibrium"``.
    bias: optional (m,) joint-torque bias (gravity ``G(q)``), shifting ``P_tau`` by ``-bias``.
    with_hit: also return the (r,) bool ``hit`` flags.
    constraints: optional ``(A, b)``, shared-actuator rows ``A f <= b`` (A (k, n)): the tendon forces
      then lie in a general polytope and the peak forces come from the fixed-iteration LP path,
      :func:`ftm_jax.metrics.general.peak_forces_general` (a ray LP that did not converge gives 0
      with ``hit`` False; that function also returns the convergence flags and residuals).

  Returns:
    (r,) peak forces in newtons, or ``(forces, hit)`` if ``with_hit``.

  References:
    Li et al. 2024, eqs. 14 and 17.
  """
  if constraints is not None:
    from ftm_jax.metrics import general  # imported here: general imports this module
    n = jnp.shape(coupling)[1]
    res = general.peak_forces_general(jac, coupling,
                                      general.tendon_polytope(n, f_min, f_max, constraints),
                                      directions, model=model, bias=bias)
    return (res.forces, res.hit) if with_hit else res.forces
  jac, coupling, directions = linalg.as_float(jac), linalg.as_float(coupling), linalg.as_float(directions)
  _check(jac, coupling, directions)
  if bias is not None:
    bias = linalg.as_float(bias)
    chex.assert_shape(bias, (jac.shape[1],))
  forces, hit = peak_forces_batched(jac, coupling, f_min, f_max, directions, model=model, bias=bias)
  return (forces, hit) if with_hit else forces


def weighted_mean(values, weights):
  """``sum_i w_i v_i / sum_i w_i`` over the leading axis of values (r, *batch): eq. 17's ``1/||w||``
  read as the L1 norm (NOTES.md)."""
  weights = linalg.pad_batch(linalg.as_float(weights), 1, jnp.ndim(values) - 1)
  return linalg.sum_leading(weights * values) / jnp.sum(weights, axis=0)


def force_index(jac, coupling, f_min, f_max, directions, weights, *, model: str = "projection",
                bias=None, method: str = "directions", constraints=None):
  """Force Index ``J_f(q) = (1/||w||_1) sum_i w_i max(z_i)`` (eq. 17), in newtons; with
  ``method="surface"``, the mean peak force that eq. 17 approximates (eq. 16).

  Args:
    jac: (3, m) translational fingertip Jacobian.
    coupling: (m, n) coupling matrix (metres).
    f_min: scalar or (n,) minimal tendon forces (N).
    f_max: scalar or (n,) maximal tendon forces (N).
    directions: (r, 3) unit directions, ``D[0]`` the FMV.
    weights: (r,) non-negative weights, not all zero.
    model: ``"projection"`` (eq. 14) or ``"equilibrium"``; see :func:`peak_forces`.
    bias: optional (m,) joint-torque bias.
    method: ``"directions"`` (eq. 17, default) or ``"surface"``: eq. 16, the area-weighted mean of
      ``||x||`` over ``∂P ∩ {d0 . x >= 0}`` with ``d0 = directions[0]`` (the weights are not used;
      projection model; see :func:`ftm_jax.metrics.surface.mean_peak_force_surface`).
    constraints: optional ``(A, b)`` shared-actuator rows ``A f <= b``: the LP path (see
      :func:`peak_forces`; ``method="directions"`` only).

  Returns:
    Scalar FI; directions with no hit contribute 0 (see :func:`peak_forces`).

  References:
    Li et al. 2024, eqs. 16-17.
  """
  weights = linalg.as_float(weights)
  chex.assert_rank(weights, 1)
  chex.assert_equal(weights.shape[0], jnp.shape(directions)[0])
  if method == "surface" and constraints is not None:
    raise ValueError("method='surface' needs box tendon limits (no constraints)")
  if method == "surface":
    from ftm_jax.metrics import surface  # imported here: surface imports this module
    return surface.mean_peak_force_surface(jac, coupling, f_min, f_max, linalg.as_float(directions)[0],
                                           model=model, bias=bias).mean
  if method != "directions":
    raise ValueError(f"method must be 'directions' (eq. 17) or 'surface' (eq. 16), got {method!r}")
  z = peak_forces(jac, coupling, f_min, f_max, directions, model=model, bias=bias,
                  constraints=constraints)
  return weighted_mean(z, weights)
