"""Dynamic Manipulability Index on the exact zonotope path (paper Sec. III-C, eqs. 18-20).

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
  """Exact ``R(P_acc)`` (eqs. 19-20) for a trailing batch: jac (3, m, *batch), mass (m, m, *batch),
  bias (m, *batch) or None; the public entry point is :func:`ftm_jax.metrics.front.acceleration_radius`.

  Returns:
    (*batch) radii (m/s^2); 0 where P_acc is flat or excludes the origin.

  References:
    Li et al. 2024, eqs. 19-20.
  """
  return zt.inscribed_radius(zt.facets(acceleration_zonotope(jac, mass, coupling, f_min, f_max,
                                                             bias=bias)))


def acceleration_zonotope(jac, mass, coupling, f_min, f_max, *, bias=None) -> zt.Zonotope:
  """``P_acc = J M^{-1} P_tau`` (eq. 19) in R^3 for a trailing batch; arguments as in
  :func:`acceleration_radius_batched`."""
  p_tau = zt.box_zonotope(coupling, f_min, f_max, bias)
  return zt.linear_image(acceleration_map(jac, mass), p_tau)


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


def dynamic_manipulability_index(radius, r_max):
  """DMI ``R(P_acc) / R_max`` (eq. 20); 0 where ``R_max`` is 0.

  Args:
    radius: ``R(P_acc)`` (m/s^2), any shape.
    r_max: the normalisation ``R_max`` (broadcasts against radius).

  Returns:
    The DMI, radius's shape.

  References:
    Li et al. 2024, eq. 20.
  """
  r_max = jnp.asarray(r_max, jnp.result_type(radius))
  return jnp.where(r_max > 0, radius / jnp.where(r_max > 0, r_max, 1.0), 0.0)
