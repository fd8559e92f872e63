"""Joint Limits Index (paper Sec. III-D, eqs. 21-23).

References:
  Li et al. 2024, eqs. 21-23; Vahrenkamp, Asfour, "Representing the robot's workspace through
  constrained manipulability analysis", Autonomous Robots 38, 2015.
"""

from __future__ import annotations

import chex
import jax.numpy as jnp

from ftm_jax.geometry import linalg


def joint_penalty(q, q_min, q_max):
  """Per-joint penalty ``P_{q,i} = 1 / sqrt(1 + |grad h(q_i)|)`` (eqs. 21-22), elementwise; q may
  carry a trailing batch, q (m, *batch) with limits (m,).

  ``grad h = (q_max - q_min)^2 (2q - q_max - q_min) / (4 (q_max - q)^2 (q_min - q)^2)``. Written as
  ``sqrt(den / (den + num))`` so it is exact and finite up to the limits: 1 at mid-range, 0 at and
  beyond either limit.
  """
  q, q_min, q_max = (jnp.asarray(x, dtype=jnp.result_type(float)) for x in (q, q_min, q_max))
  nb = max(q.ndim - 1, 0)
  q_min = linalg.pad_batch(q_min, q_min.ndim, nb) if q_min.ndim == 1 else q_min
  q_max = linalg.pad_batch(q_max, q_max.ndim, nb) if q_max.ndim == 1 else q_max
  num = (q_max - q_min) ** 2 * jnp.abs(2 * q - q_max - q_min)
  den = 4 * (q_max - q) ** 2 * (q_min - q) ** 2
  inside = (q > q_min) & (q < q_max)
  ratio = jnp.where(inside, den / jnp.where(inside, den + num, 1.0), 1.0)
  return jnp.where(inside, jnp.sqrt(ratio), 0.0)


def joint_limit_index(q, q_min, q_max):
  """JLI ``prod_i P_{q,i}(q_i)`` (eq. 23), in [0, 1]: 1 at mid-range, 0 at or outside a limit.

  Args:
    q: (m,) joint configuration (rad).
    q_min: (m,) lower joint limits.
    q_max: (m,) upper joint limits.

  Returns:
    Scalar JLI.

  References:
    Li et al. 2024, eq. 23.
  """
  chex.assert_rank(q, 1)
  return joint_limit_index_batched(q, q_min, q_max)


def joint_limit_index_batched(q, q_min, q_max):
  """:func:`joint_limit_index` of a trailing batch: q (m, *batch), limits (m,); returns (*batch)."""
  return linalg.prod_leading(joint_penalty(q, q_min, q_max))
