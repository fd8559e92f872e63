"""Fingertip Manipulability (paper Sec. III-E, eq. 24), and all metrics of one configuration at once.

References:
  Li et al. 2024, eq. 24.
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax.numpy as jnp

from ftm_jax.geometry import linalg
from ftm_jax.metrics import force, front, joint_limits
from ftm_jax.metrics.spec import FingerSpec


def fingertip_manipulability(fi, dmi, jli):
  """FtM ``M(q) = JLI(q) * DMI(q) * FI(q)`` (eq. 24), in newtons.

  Args:
    fi: Force Index (N), eq. 17.
    dmi: normalised DMI ``R / R_max`` in [0, 1], eq. 20.
    jli: Joint Limits Index in [0, 1], eq. 23.

  Returns:
    FtM, same shape as the broadcast inputs.
  """
  return jli * dmi * fi


class Assessment(NamedTuple):
  """Metrics of one configuration before the DMI is normalised.

  Attributes:
    peak_forces: (r,) peak force along each direction (N).
    hit: (r,) False where a peak force is a defined fallback (see ``peak_forces``).
    fi: Force Index (N).
    radius: ``R(P_acc)`` (m/s^2), not normalised.
    jli: Joint Limits Index.
  """
  peak_forces: jnp.ndarray
  hit: jnp.ndarray
  fi: jnp.ndarray
  radius: jnp.ndarray
  jli: jnp.ndarray

  def score(self):
    """``JLI * R * FI``: FtM times ``R_max``, so it ranks configurations before R_max is known."""
    return self.jli * self.radius * self.fi


def assess(spec: FingerSpec, jac, mass, q, *, bias=None, model: str = "projection",
           coupling=None) -> Assessment:
  """FI, ``R(P_acc)`` and JLI of one configuration of a finger (eqs. 17, 20, 23).

  The metrics work in the finger's k independent coordinates (its m joints unless the MJCF couples
  some, :class:`ftm_jax.hand.chain.JointCoupling`), JLI on all m joints.

  Args:
    spec: the finger's :class:`FingerSpec`.
    jac: (3, k) translational fingertip Jacobian in the frame of ``spec.directions``.
    mass: (k, k) finger mass matrix.
    q: (m,) joint configuration.
    bias: optional (k,) joint-torque bias (gravity minus passive spring torques).
    model: fingertip force set, see :func:`ftm_jax.peak_forces`.
    coupling: optional (k, n) coupling matrix of this configuration (moment arms from an MJCF's
      tendons); default ``spec.coupling``.

  Returns:
    An :class:`Assessment`.
  """
  k = spec.num_coordinates
  chex.assert_shape(q, (spec.num_joints,))
  chex.assert_shape(jac, (3, k))
  chex.assert_shape(mass, (k, k))
  if coupling is not None:
    chex.assert_shape(coupling, (k, spec.num_tendons))
  return _assess_trailing(spec, jac, mass, q, bias, model, coupling)


def _assess_trailing(spec, jac, mass, q, bias, model, coupling=None):
  dt = jnp.result_type(float)
  c = jnp.asarray(spec.coupling if coupling is None else coupling, dt)
  jac, mass = jnp.asarray(jac, dt), jnp.asarray(mass, dt)
  bias = None if bias is None else jnp.asarray(bias, dt)
  lower_rank = spec.actuation == "mjcf"  # an MJCF's actuation may be underactuated
  z, hit = front.peak_forces_trailing(jac, c, spec.f_min, spec.f_max,
                                      jnp.asarray(spec.directions, dt), model=model, bias=bias,
                                      constraints=spec.constraints, lower_rank=lower_rank)
  radius = front.acceleration_radius_trailing(jac, mass, c, spec.f_min, spec.f_max, bias=bias,
                                              constraints=spec.constraints)
  jli = joint_limits.joint_limit_index_batched(jnp.asarray(q, dt), spec.q_min, spec.q_max)
  return Assessment(z, hit, force.weighted_mean(z, spec.weights), radius, jli)


def assess_batch(spec: FingerSpec, jac, mass, q, *, bias=None, model: str = "projection",
                 coupling=None) -> Assessment:
  """:func:`assess` for a batch of B configurations, computed in a trailing-batch layout.

  Same values as ``jax.vmap(assess)``, but the batch is moved to the innermost axis so that the
  exact zonotope arithmetic vectorises over configurations (see :mod:`ftm_jax.geometry.linalg`);
  this is the form the map builder uses. A B whose rows would be 4 KiB apart is computed padded
  (:func:`ftm_jax.geometry.linalg.unaliased`).

  Args:
    spec: the finger's :class:`FingerSpec`.
    jac: (B, 3, k) Jacobians.
    mass: (B, k, k) mass matrices.
    q: (B, m) configurations.
    bias: optional (B, k) joint-torque biases.
    model: fingertip force set.
    coupling: optional (B, k, n) coupling matrices of the configurations (MJCF tendons).

  Returns:
    An :class:`Assessment` with a leading batch axis on every field.
  """
  k = spec.num_coordinates
  chex.assert_rank([jac, mass, q], [3, 3, 2])
  chex.assert_shape(jac, (None, 3, k))
  chex.assert_shape(mass, (None, k, k))
  chex.assert_shape(q, (None, spec.num_joints))
  b = jac.shape[0]
  width = linalg.unaliased(b)  # a batch with 4 KiB-aligned rows is computed padded
  move = lambda x: None if x is None else linalg.pad_trailing(jnp.moveaxis(x, 0, -1), width)
  a = _assess_trailing(spec, move(jac), move(mass), move(q), move(bias), model, move(coupling))
  return Assessment(*(jnp.moveaxis(x[..., :b], -1, 0) for x in a))
