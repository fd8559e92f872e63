"""Inverse-kinematics steps of one finger: damped least squares, joint clamping, and the nullspace
refinement step; pure functions of one configuration (compose with ``jax.vmap``).

References:
  Wampler, "Manipulator inverse kinematic solutions based on vector formulations and damped
  least-squares methods", IEEE Trans. SMC 16(1), 1986.
  Liegeois, "Automatic supervisory control of the configuration and behavior of multibody
  mechanisms", IEEE Trans. SMC 7(12), 1977 (gradient projection onto the Jacobian nullspace).
"""

from __future__ import annotations

import chex
import jax.numpy as jnp

from ftm_jax.geometry import linalg


def dls_correction(jac, err, damping):
  """``J^T (J J^T + lambda^2 I)^{-1} err`` with ``lambda^2 = damping^2 tr(J J^T) / 3`` (scale-free).

  Args:
    jac: (3, m) Jacobian.
    err: (3,) task-space error.
    damping: damping factor.

  Returns:
    (m,) joint correction.
  """
  gram = jac @ jac.T
  gram = gram + (damping ** 2) * jnp.trace(gram) / 3.0 * jnp.eye(3, dtype=jac.dtype)
  return jac.T @ linalg.spd_solve(gram, err[:, None])[:, 0]


def clip_inside(q, q_min, q_max):
  """q clipped strictly inside its limits (by 1e-6 of each range)."""
  span = q_max - q_min
  return jnp.clip(q, q_min + 1e-6 * span, q_max - 1e-6 * span)


def dls_step(jac, err, q, q_min, q_max, *, damping: float = 1e-2, max_step: float = 0.01):
  """One damped-least-squares IK step ``q + J^T (J J^T + lambda^2 I)^{-1} e``, clipped to the limits.

  The task-space error is capped at ``max_step`` metres per step.

  Args:
    jac: (3, m) fingertip Jacobian at q.
    err: (3,) target minus fingertip.
    q: (m,) configuration.
    q_min: (m,) lower limits.
    q_max: (m,) upper limits.
    damping: damping factor (:func:`dls_correction`).
    max_step: largest task-space correction (m).

  Returns:
    (m,) the next configuration.
  """
  n = jnp.linalg.norm(err)
  err = err * jnp.minimum(1.0, max_step / jnp.maximum(n, 1e-12))
  return clip_inside(q + dls_correction(jac, err, damping), q_min, q_max)


def clamped_step(jac, err, q, q_min, q_max, damping, max_step):
  """:func:`dls_step`, then the same step again with the joints it clipped at a limit held there
  (their Jacobian columns removed), so the free joints make up for them ("joint clamping")."""
  first = dls_step(jac, err, q, q_min, q_max, damping=damping, max_step=max_step)
  span = q_max - q_min
  blocked = (first <= q_min + 2e-6 * span) | (first >= q_max - 2e-6 * span)
  second = dls_step(jnp.where(blocked[None, :], 0.0, jac), err, q, q_min, q_max, damping=damping,
                    max_step=max_step)
  return jnp.where(blocked, first, second)


def nullspace_basis(jac, *, rank: int = 3):
  """Orthonormal basis (m, m - rank) of the nullspace of a (rank, m) Jacobian of full row rank.

  Greedy Gram-Schmidt on the columns of the projector ``N = I - J^T (J J^T)^{-1} J``: the column of
  largest norm is normalised and deflated, ``m - rank`` times (unrolled; no derivative is taken
  through it).

  Args:
    jac: (rank, m) Jacobian.
    rank: its number of rows.

  Returns:
    (m, m - rank) basis U with ``J U ~ 0`` and ``U^T U = I``.
  """
  chex.assert_rank(jac, 2)
  m = jac.shape[1]
  dt = jac.dtype
  gram = jac @ jac.T
  scale = jnp.trace(gram) / rank
  inv_j = linalg.spd_solve(gram + 1e-9 * scale * jnp.eye(rank, dtype=dt), jac)  # (rank, m)
  proj = jnp.eye(m, dtype=dt) - jac.T @ inv_j
  basis = []
  for _ in range(m - rank):
    norms = jnp.sum(proj * proj, axis=0)
    col = jnp.take(proj, jnp.argmax(norms), axis=1)
    u = col / jnp.sqrt(jnp.maximum(jnp.max(norms), jnp.finfo(dt).tiny))
    basis.append(u)
    proj = proj - u[:, None] * (u @ proj)[None, :]
  return jnp.stack(basis, axis=1)


def refine_step(jac, tip, target, q, ascent, q_min, q_max, alpha, correction, damping):
  """One nullspace refinement step of a single configuration.

  ``q + alpha * ascent / |ascent| + J^T (J J^T + lambda^2 I)^{-1} correction (target - tip)``,
  clipped strictly inside the limits: a normalised step along a nullspace ascent direction plus the
  DLS correction of :func:`dls_correction` pulling the tip toward the target.

  Args:
    jac: (3, m) fingertip Jacobian.
    tip: (3,) fingertip position.
    target: (3,) voxel centre.
    q: (m,) configuration.
    ascent: (m,) the projected gradient ``N grad`` (an ascent direction in the nullspace).
    q_min: (m,) lower limits.
    q_max: (m,) upper limits.
    alpha: nullspace step length (rad).
    correction: fraction of ``target - tip`` to remove.
    damping: DLS damping factor.

  Returns:
    (m,) the next configuration.
  """
  chex.assert_rank([jac, ascent, q], [2, 1, 1])
  dt = jac.dtype
  norm = jnp.linalg.norm(ascent)
  ok = norm > jnp.finfo(dt).tiny
  dq = jnp.where(ok, alpha / jnp.where(ok, norm, 1.0), 0.0) * ascent
  dq = dq + dls_correction(jac, correction * (target - tip), damping)
  return clip_inside(q + dq, q_min, q_max)
