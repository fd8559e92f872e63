"""Peak fingertip forces and the Force Index on the exact zonotope path (paper Sec. III-B, eqs. 13-17).

Box tendon limits make every set here a zonotope, so everything is closed form. Two fingertip-force
sets are offered:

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

from typing import NamedTuple

import chex
import jax.numpy as jnp

from ftm_jax.geometry import linalg
from ftm_jax.geometry import zonotope as zt

MODELS = ("projection", "equilibrium")


#: ``J^{+T}`` of a (3, m, *batch) Jacobian (eq. 14), from :mod:`ftm_jax.geometry.linalg`.
pinv_transpose = linalg.pinv_transpose


def check(jac, coupling, directions):
  """Shape checks of one configuration's (3, m) J, (m, n) C and (r, 3) D."""
  chex.assert_rank([jac, coupling, directions], [2, 2, 2])
  chex.assert_axis_dimension(jac, 0, 3)
  chex.assert_axis_dimension(directions, 1, 3)
  chex.assert_equal(jac.shape[1], coupling.shape[0])


def torque_facets(coupling, f_min, f_max) -> zt.HalfSpaces:
  """Facets of the (unbiased) torque zonotope ``P_tau = C [f_min, f_max]^n`` in R^m (eq. 13)."""
  return zt.facets(zt.box_zonotope(linalg.as_float(coupling), f_min, f_max))


def peak_forces_batched(jac, coupling, f_min, f_max, directions, *, model="projection", bias=None,
                        lower_rank: bool = False):
  """Exact peak fingertip forces along each direction (the ``max(z)`` of eq. 17), trailing batch.

  ``z_i = max{z >= 0 : z d_i in P}`` with ``P = J^{+T} (C [f_min, f_max]^n - bias)`` (eq. 14,
  ``model="projection"``) or ``P = {f : J^T f in C [f_min, f_max]^n - bias}`` (``"equilibrium"``),
  ``z_i = min_{a.d_i > 0} h(a) / (a.d_i)`` over the zonotope's facets. The public entry point, with
  the defined values and the LP path, is :func:`ftm_jax.metrics.front.peak_forces`.

  Args:
    jac: (3, m, *batch) Jacobians.
    coupling: (m, n) coupling matrix (metres), or (m, n, *batch) per configuration (moment arms
      from an MJCF's tendons).
    f_min: scalar or (n,) minimal tendon forces (N).
    f_max: scalar or (n,) maximal tendon forces (N).
    directions: (r, 3) unit directions.
    model: ``"projection"`` or ``"equilibrium"``.
    bias: optional (m, *batch) joint-torque bias.
    lower_rank: the force set may be lower-dimensional (an underactuated finger: fewer independent
      inputs than 3, or than its coordinates): exact facets of such zonotopes
      (:func:`ftm_jax.geometry.zonotope.facets`), so a ray meets it where it does and misses it
      elsewhere (0 with ``hit`` False). Needed with the equilibrium model only up to m = 3; for
      m > 3 a rank-deficient equilibrium set is not computed here (see
      :func:`ftm_jax.hand.model.actuation_report`).

  Returns:
    ``(forces (r, *batch), hit (r, *batch))``.

  References:
    Li et al. 2024, eqs. 14 and 17.
  """
  if model == "projection":
    return projected_peak_forces(projected_force_set(jac, coupling, f_min, f_max, directions,
                                                     bias), lower_rank=lower_rank)
  elif model == "equilibrium":
    if jnp.ndim(coupling) > 2:  # P_tau changes with the configuration
      h = zt.facets(zt.box_zonotope(coupling, f_min, f_max, bias),
                    lower_rank=lower_rank and jnp.shape(coupling)[0] <= 3)
    else:
      h = zt.facets(zt.box_zonotope(linalg.as_float(coupling), f_min, f_max),
                    lower_rank=lower_rank and jnp.shape(coupling)[0] <= 3)
      if bias is not None:
        h = zt.shift(h, -bias)
    u = linalg.matmul(directions, jac)  # (r, m, *batch): J^T d_i for every i
    rays = zt.ray_lengths(h, u, lower_rank=lower_rank and jnp.shape(coupling)[0] <= 3)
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


class ProjectedForceSet(NamedTuple):
  """The projection model's force set in the frame of ``J^T = Q R`` (eq. 14), trailing batch.

  ``P = J^{+T} P_tau = R^{-1} W`` with ``W = Q^T P_tau``, and ``z d`` is in P iff ``z (R d)`` is in
  W. Shooting along ``R d`` in W keeps the error at ~cond(J) eps; the facets of ``J^{+T} P_tau``
  itself (generators nearly parallel when J is near-singular) would lose ~cond(J)^2 eps.

  Attributes:
    zonotope: W (centre (3, *batch), generators (3, n, *batch)).
    rays: (r, 3, *batch) the rows ``R d_i``.
    ok: (*batch) False where ``J J^T`` is singular to working precision.
  """
  zonotope: zt.Zonotope
  rays: jnp.ndarray
  ok: jnp.ndarray


def projected_force_set(jac, coupling, f_min, f_max, directions, bias=None) -> ProjectedForceSet:
  """:class:`ProjectedForceSet` of Jacobians (3, m, *batch) (eq. 14); arguments as in
  :func:`peak_forces_batched`."""
  qt, r, ok = linalg.thin_qr(jac)
  p_tau = zt.box_zonotope(coupling, f_min, f_max, bias)
  return ProjectedForceSet(zt.linear_image(qt, p_tau),
                           linalg.matmul(directions, linalg.transpose(r)), ok)


def projected_peak_forces(s: ProjectedForceSet, *, lower_rank: bool = False,
                          binding: bool = False):
  """Exact peak forces along each direction of a :class:`ProjectedForceSet`: ray shooting along
  ``R d_i`` in W's facets (eqs. 14, 17).

  Returns:
    ``(forces (r, *batch), hit (r, *batch))``, and with ``binding`` also the (r, *batch) row of
    :func:`ftm_jax.geometry.zonotope.facets` of W that bounds each force.
  """
  h = zt.facets(s.zonotope, lower_rank=lower_rank)
  rays = zt.ray_lengths(h, s.rays, lower_rank=lower_rank, binding=binding)
  hit = rays.hit & s.ok[None]
  out = jnp.where(hit, rays.length, 0.0), hit
  return out + (rays.facet,) if binding else out


def weighted_mean(values, weights):
  """``sum_i w_i v_i / sum_i w_i`` over the leading axis of values (r, *batch): eq. 17's ``1/||w||``
  read as the L1 norm (docs/conventions.md)."""
  weights = linalg.pad_batch(linalg.as_float(weights), 1, jnp.ndim(values) - 1)
  return linalg.sum_leading(weights * values) / jnp.sum(weights, axis=0)
