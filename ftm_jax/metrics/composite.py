"""Fingertip Manipulability (paper Sec. III-E, eq. 24), and all metrics of one configuration at once.

References:
  Li et al. 2024, eq. 24.
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax.numpy as jnp

from ftm_jax.metrics import dynamic, force, joint_limits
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


def assess(spec: FingerSpec, jac, mass, q, *, bias=None, model: str = "projection") -> Assessment:
  """FI, ``R(P_acc)`` and JLI of one configuration of a finger (eqs. 17, 20, 23).

  Args:
    spec: the finger's :class:`FingerSpec`.
    jac: (3, m) translational fingertip Jacobian in the frame of ``spec.directions``.
    mass: (m, m) finger mass matrix.
    q: (m,) joint configuration.
    bias: optional (m,) joint-torque bias (gravity).
    model: fingertip force set, see :func:`ftm_jax.peak_forces`.

  Returns:
    An :class:`Assessment`.
  """
  chex.assert_shape(q, (spec.num_joints,))
  z, hit = force.peak_forces(jac, spec.coupling, spec.f_min, spec.f_max, spec.directions,
                             model=model, bias=bias, with_hit=True)
  fi = force.weighted_mean(z, spec.weights)
  radius = dynamic.acceleration_radius(jac, mass, spec.coupling, spec.f_min, spec.f_max, bias=bias)
  jli = joint_limits.joint_limit_index(q, spec.q_min, spec.q_max)
  return Assessment(z, hit, fi, radius, jli)
