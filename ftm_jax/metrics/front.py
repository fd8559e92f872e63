"""The metrics' one front: peak forces, Force Index and ``R(P_acc)``, on the exact or the LP path.

Box tendon limits (``constraints=None``) make every set a zonotope: :mod:`ftm_jax.metrics.force` and
:mod:`ftm_jax.metrics.dynamic` compute it in closed form. Shared-actuator rows ``A f <= b``
(``constraints=(A, b)``) take :mod:`ftm_jax.metrics.lp_path`. ``force_index(..., method="surface")``
is the paper's eq. 16 (:mod:`ftm_jax.metrics.surface`). The choice is made here and nowhere else:
:func:`ftm_jax.metrics.composite.assess` and the maps call the ``*_trailing`` functions below.

Defined values, never NaN: a peak force along a direction the polytope does not bound or that misses
it, and every peak force where ``J J^T`` is singular to working precision (projection model), is 0
with ``hit = False``; a flat or origin-excluding ``P_acc`` has ``R = 0``.

References:
  Li, Ganguly, Figueredo, Haddadin, "The Fingertip Manipulability Assessment of Tendon-driven
  Multi-fingered Hands", IEEE RA-L 9(3), 2024, eqs. 13-20.
"""

from __future__ import annotations

import chex
import jax.numpy as jnp

from ftm_jax.geometry import linalg
from ftm_jax.metrics import dynamic, force, lp_path, surface

METHODS = ("directions", "surface")


def peak_forces_trailing(jac, coupling, f_min, f_max, directions, *, model: str = "projection",
                         bias=None, constraints=None, lower_rank: bool = False):
  """Peak forces for a trailing batch (jac (3, m, *batch), bias (m, *batch), coupling (m, n) or
  (m, n, *batch)), either path; ``lower_rank``: see :func:`ftm_jax.metrics.force.peak_forces_batched`.

  Returns:
    ``(forces (r, *batch), hit (r, *batch))``.
  """
  if constraints is None:
    return force.peak_forces_batched(jac, coupling, f_min, f_max, directions, model=model,
                                     bias=bias, lower_rank=lower_rank)
  limits = lp_path.tendon_polytope(jnp.shape(coupling)[1], f_min, f_max, constraints)
  res = lp_path.peak_forces_batched(jac, coupling, limits, directions, model=model, bias=bias)
  return res.forces, res.hit


def acceleration_radius_trailing(jac, mass, coupling, f_min, f_max, *, bias=None, constraints=None):
  """``R(P_acc)`` for a trailing batch (jac (3, m, *batch), mass (m, m, *batch)), either path."""
  if constraints is None:
    return dynamic.acceleration_radius_batched(jac, mass, coupling, f_min, f_max, bias=bias)
  limits = lp_path.tendon_polytope(jnp.shape(coupling)[1], f_min, f_max, constraints)
  return lp_path.acceleration_radius_batched(jac, mass, coupling, limits, bias=bias).radius


def peak_forces(jac, coupling, f_min, f_max, directions, *, model: str = "projection", bias=None,
                with_hit: bool = False, constraints=None):
  """Peak fingertip force along each direction (the ``max(z)`` of eq. 17).

  ``z_i = max{z >= 0 : z d_i in P}`` with ``P = J^{+T} (C F - bias)`` (eq. 14,
  ``model="projection"``) or ``P = {f : J^T f in C F - bias}`` (``"equilibrium"``), where
  ``F = {f : f_min <= f <= f_max}`` (and ``A f <= b`` with ``constraints``). On box limits computed
  exactly from the zonotope's facets, ``z_i = min_{a.d_i > 0} h(a) / (a.d_i)``; with constraints by
  a fixed-iteration LP per ray (an LP that did not converge gives 0 with ``hit`` False;
  :func:`ftm_jax.metrics.lp_path.peak_forces_batched` also returns convergence flags and residuals).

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
    constraints: optional ``(A, b)``, shared-actuator rows ``A f <= b`` (A (k, n)).

  Returns:
    (r,) peak forces in newtons, or ``(forces, hit)`` if ``with_hit``.

  References:
    Li et al. 2024, eqs. 14 and 17.
  """
  jac, coupling, directions = (linalg.as_float(x) for x in (jac, coupling, directions))
  force.check(jac, coupling, directions)
  if bias is not None:
    bias = linalg.as_float(bias)
    chex.assert_shape(bias, (jac.shape[1],))
  z, hit = peak_forces_trailing(jac, coupling, f_min, f_max, directions, model=model, bias=bias,
                                constraints=constraints)
  return (z, hit) if with_hit else z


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
      projection model; :func:`ftm_jax.metrics.surface.mean_peak_force_surface`).
    constraints: optional ``(A, b)`` shared-actuator rows ``A f <= b``: the LP path
      (``method="directions"`` only).

  Returns:
    Scalar FI; directions with no hit contribute 0 (see :func:`peak_forces`).

  References:
    Li et al. 2024, eqs. 16-17.
  """
  weights = linalg.as_float(weights)
  chex.assert_rank(weights, 1)
  chex.assert_equal(weights.shape[0], jnp.shape(directions)[0])
  if method not in METHODS:
    raise ValueError(f"method must be 'directions' (eq. 17) or 'surface' (eq. 16), got {method!r}")
  if method == "surface":
    if constraints is not None:
      raise ValueError("method='surface' needs box tendon limits (no constraints)")
    return surface.mean_peak_force_surface(jac, coupling, f_min, f_max,
                                           linalg.as_float(directions)[0], model=model,
                                           bias=bias).mean
  z = peak_forces(jac, coupling, f_min, f_max, directions, model=model, bias=bias,
                  constraints=constraints)
  return force.weighted_mean(z, weights)


def acceleration_radius(jac, mass, coupling, f_min, f_max, *, bias=None, constraints=None):
  """``R(P_acc)``: radius of the largest origin-centred ball in ``P_acc = J M^{-1} P_tau`` (eqs. 19-20).

  Not normalised: divide by ``R_max`` for the DMI (:func:`dynamic_manipulability_index`). Units
  m/s^2. With ``constraints`` it comes from ray-shooting LPs
  (:func:`ftm_jax.metrics.lp_path.acceleration_radius_batched`: ``R <= R_lp <= R / cos(theta)``, 0
  where its LPs did not converge).

  Defined values: a rank-deficient ``J M^{-1} C`` (singular J) makes P_acc flat and R = 0; a bias that
  pushes the origin out of P_acc gives R = 0.

  Args:
    jac: (3, m) translational fingertip Jacobian.
    mass: (m, m) symmetric positive definite finger mass matrix.
    coupling: (m, n) coupling matrix (metres).
    f_min: scalar or (n,) minimal tendon forces (N).
    f_max: scalar or (n,) maximal tendon forces (N).
    bias: optional (m,) joint-torque bias (gravity), shifting ``P_tau`` by ``-bias``.
    constraints: optional ``(A, b)``, shared-actuator rows ``A f <= b``.

  Returns:
    Scalar radius.

  References:
    Li et al. 2024, eqs. 19-20.
  """
  jac, mass, coupling, bias = dynamic.check_inputs(jac, mass, coupling, bias)
  return acceleration_radius_trailing(jac, mass, coupling, f_min, f_max, bias=bias,
                                      constraints=constraints)


dynamic_manipulability_index = dynamic.dynamic_manipulability_index
