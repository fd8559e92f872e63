"""Dynamic Manipulability Index (paper Sec. III-C, eqs. 18-20).

``P_acc = J M^{-1} P_tau`` (eq. 19) is a zonotope in R^3; ``R(P_acc)`` is the radius of the largest
origin-centred ball inside it, ``min_a h(a)`` over its unit facet normals, and the DMI is
``R / R_max`` (eq. 20) with ``R_max`` the largest R over the finger's sampled configurations.

References:
  Li et al. 2024, eqs. 18-20. Graettinger, Krogh, "The acceleration radius: a global performance measure
  for robotic manipulators", IEEE J. Robot. Autom. 4(1), 1988.
"""

from __future__ import annotations

import chex
import jax.numpy as jnp

from ftm_jax.geometry import linalg
from ftm_jax.geometry import zonotope as zt


def acceleration_map(jac, mass):
  """``J M^{-1}`` (3, m, *batch) for an SPD mass matrix (m, m, *batch), by an unrolled Cholesky
  solve."""
  return linalg.transpose(linalg.spd_solve(mass, linalg.transpose(jac)))


def acceleration_radius_batched(jac, mass, coupling, f_min, f_max, *, bias=None):
  """:func:`acceleration_radius` for a trailing batch: jac (3, m, *batch), mass (m, m, *batch)."""
  p_tau = zt.box_zonotope(coupling, f_min, f_max, bias)
  p_acc = zt.linear_image(acceleration_map(jac, mass), p_tau)
  return zt.inscribed_radius(zt.facets(p_acc))


def check_inputs(jac, mass, coupling, bias=None):
  """Floating-point copies of one configuration's (3, m) J, (m, m) M, (m, n) C and optional (m,)
  bias, with their shapes checked (shared by the exact and the LP path)."""
  jac, mass, coupling = linalg.as_float(jac), linalg.as_float(mass), linalg.as_float(coupling)
  chex.assert_rank([jac, mass, coupling], 2)
  chex.assert_axis_dimension(jac, 0, 3)
  chex.assert_shape(mass, (jac.shape[1], jac.shape[1]))
  chex.assert_equal(coupling.shape[0], jac.shape[1])
  if bias is not None:
    bias = linalg.as_float(bias)
    chex.assert_shape(bias, (jac.shape[1],))
  return jac, mass, coupling, bias


def acceleration_radius(jac, mass, coupling, f_min, f_max, *, bias=None, constraints=None):
  """``R(P_acc)``: radius of the largest origin-centred ball in ``P_acc = J M^{-1} P_tau`` (eqs. 19-20).

  Not normalised: divide by ``R_max`` for the DMI. Units m/s^2.

  Defined values: a rank-deficient ``J M^{-1} C`` (singular J) makes P_acc flat and R = 0; a bias that
  pushes the origin out of P_acc gives R = 0.

  Args:
    jac: (3, m) translational fingertip Jacobian.
    mass: (m, m) symmetric positive definite finger mass matrix.
    coupling: (m, n) coupling matrix (metres).
    f_min: scalar or (n,) minimal tendon forces (N).
    f_max: scalar or (n,) maximal tendon forces (N).
    bias: optional (m,) joint-torque bias (gravity), shifting ``P_tau`` by ``-bias``.
    constraints: optional ``(A, b)``, shared-actuator rows ``A f <= b``: the tendon forces then lie
      in a general polytope and R comes from ray-shooting LPs,
      :func:`ftm_jax.metrics.general.acceleration_radius_general` (``R <= R_lp <= R / cos(theta)``;
      0 where its LPs did not converge; that function also returns the flags).

  Returns:
    Scalar radius.

  References:
    Li et al. 2024, eqs. 19-20.
  """
  if constraints is not None:
    from ftm_jax.metrics import general  # imported here: general imports this module
    n = jnp.shape(coupling)[1]
    return general.acceleration_radius_general(
        jac, mass, coupling, general.tendon_polytope(n, f_min, f_max, constraints),
        bias=bias).radius
  jac, mass, coupling, bias = check_inputs(jac, mass, coupling, bias)
  return acceleration_radius_batched(jac, mass, coupling, f_min, f_max, bias=bias)


def dynamic_manipulability_index(radius, r_max):
  """DMI ``R(P_acc) / R_max`` (eq. 20); 0 where ``R_max`` is 0."""
  r_max = jnp.asarray(r_max)
  return jnp.where(r_max > 0, radius / jnp.where(r_max > 0, r_max, 1.0), 0.0)
