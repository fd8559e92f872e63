"""The score the grasp searches maximise, and eqs. 32-33 of one pose.

    score = sum_i log(FtM_i + floor_i)                       (log of eq. 32, product -> sum)
            - reach  * sum_i dist_i / h_i                    (pulls contacts into the reachable set)
            - constraint * sum_i relu(margin * size - g_i) / h_i   (pulls eq. 33 back in)
            - norm * (|u|^2 - 1)^2

``floor_i`` is ``FLOOR`` times finger i's largest FtM (a tiny value: inside the workspace the score is
the log objective to within ``floor / FtM``); ``dist_i`` the distance from the contact to finger i's
reachable set (:mod:`ftm_jax.grasp.fields`); ``h_i`` the voxel size; ``g_i`` the eq. 33 value
``d0_i . (x_o - x_f(i))``; ``size`` the object's size (the largest distance of a contact from its
centre). A pose is *feasible* when every contact lies in a reachable voxel of its finger, every
eq. 33 value is > :data:`FEASIBLE_TOL` times the object size (robust to rounding) and the eq. 32
product is > 0.

References:
  Li et al. 2024, Sec. V, eqs. 32-33.
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from ftm_jax.geometry import linalg
from ftm_jax.grasp.fields import GraspFields, interpolate
from ftm_jax.grasp.rotations import (DIM, POSITION_SCALE, contact_points, matvec3,
                                     quaternion_to_matrix)

#: A pose counts as satisfying eq. 33 when every ``d0 . (x_o - x_f(i)) > FEASIBLE_TOL * size``:
#: strictly positive, with room for float32 rounding (25 nm on a 25 mm sphere; the rounding of the
#: margin is a few nm), so that a pose the search keeps satisfies eq. 33 however it is re-evaluated.
FEASIBLE_TOL = 1e-6


class Weights(NamedTuple):
  """Penalty weights and margins of the search score (see the module docstring).

  Both penalties are linear in voxels, so their gradients are bounded (a quadratic penalty's
  gradient grows without bound, and one large gradient stalls Adam for as long as its second-moment
  estimate remembers it).

  Attributes:
    reach: weight of ``dist / h``, the distance to the reachable set in voxels.
    constraint: weight of ``relu(margin * size - g) / h``, eq. 33's violation in voxels.
    margin: eq. 33 margin as a fraction of the object size: the penalty vanishes for
      ``g = d0 . (x_o - x_c) >= margin * size``.
    norm: weight of ``(|u|^2 - 1)^2`` on the quaternion.
  """
  reach: float = 1.0
  constraint: float = 2.0
  margin: float = FEASIBLE_TOL
  norm: float = 0.1


class Evaluation(NamedTuple):
  """One pose evaluated (every field for one search vector; a leading batch under ``vmap``).

  Attributes:
    score: the penalised log objective the searches maximise.
    log_objective: ``sum_i log(FtM_i + floor_i)``.
    objective: eq. 32, ``prod_i FtM_i`` where feasible, else 0.
    ftm: (n_f,) interpolated FtM at each finger's contact (N).
    margins: (n_f,) eq. 33 values ``d0_i . (x_o - x_f(i))`` (m).
    distance: (n_f,) distance of each contact to its finger's reachable set (m).
    feasible: every contact in a reachable voxel, every margin > ``FEASIBLE_TOL * size``, product
      > 0.
  """
  score: jnp.ndarray
  log_objective: jnp.ndarray
  objective: jnp.ndarray
  ftm: jnp.ndarray
  margins: jnp.ndarray
  distance: jnp.ndarray
  feasible: jnp.ndarray


def _dot3(a, b):
  """``a . b`` for (..., 3) arrays as explicit adds (see :func:`ftm_jax.grasp.rotations.matvec3`)."""
  return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def evaluate(fields: GraspFields, contacts, centre, size, z, weights: Weights = Weights(), *,
             tol: float = FEASIBLE_TOL) -> Evaluation:
  """The search score and eqs. 32-33 of one search vector (pure; jit/vmap/grad-able in ``z``).

  Args:
    fields: the fingers' :class:`GraspFields`.
    contacts: (n_f, 3) the object-frame contact of each finger (the assignment applied).
    centre: (3,) object centre, object frame.
    size: object size (m), scales eq. 33's margin.
    z: (7,) search vector.
    weights: penalty weights.
    tol: eq. 33 counts as satisfied for margins above ``tol * size``.

  Returns:
    An :class:`Evaluation`.
  """
  chex.assert_shape(z, (DIM,))
  chex.assert_shape(contacts, (fields.grid.shape[0], 3))
  pts = contact_points(z, contacts)
  x_o = matvec3(quaternion_to_matrix(z[3:]), centre) + z[:3] * POSITION_SCALE
  ftm, dist, inside = jax.vmap(interpolate)(fields.grid, fields.shape, fields.origin,
                                            fields.voxel_size, pts)
  marg = _dot3(fields.fmv, x_o[None, :] - pts)
  h = fields.voxel_size
  log_obj = linalg.sum_leading(jnp.log(jnp.maximum(ftm, 0.0) + fields.floor))
  pen = linalg.sum_leading(weights.reach * dist / h
                           + weights.constraint * jax.nn.relu(weights.margin * size - marg) / h)
  qn = z[3] * z[3] + z[4] * z[4] + z[5] * z[5] + z[6] * z[6]
  pen = pen + weights.norm * (qn - 1.0) ** 2
  prod = linalg.prod_leading(ftm)
  feasible = linalg.prod_leading(inside.astype(ftm.dtype)) * linalg.prod_leading(
      (marg > tol * size).astype(ftm.dtype)) * (prod > 0).astype(ftm.dtype) > 0.5
  return Evaluation(log_obj - pen, log_obj, jnp.where(feasible, prod, 0.0), ftm, marg, dist,
                    feasible)
