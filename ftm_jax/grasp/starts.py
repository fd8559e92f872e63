"""Starts and bounds of the grasp searches.

References:
  Li et al. 2024, Sec. V.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ftm_jax.geometry import linalg
from ftm_jax.grasp.fields import GraspFields
from ftm_jax.grasp.problem import GraspProblem
from ftm_jax.grasp.rotations import POSITION_SCALE, matvec3, quaternion_to_matrix

@functools.partial(jax.jit, static_argnames=("num",))
def sample_starts(key, fields: GraspFields, contacts, num: int):
  """``num`` search vectors (num, 7) around where the fingers do well.

  Each start draws a uniformly random rotation and, for every finger, a reachable voxel centre with
  probability proportional to its FtM; the object is placed so that its contacts' centroid lies at
  the centroid of those voxel centres.

  Args:
    key: PRNG key.
    fields: the fingers' fields.
    contacts: (num, n_f, 3) or (n_f, 3) object-frame contacts of each start's assignment.
    num: number of starts.

  Returns:
    (num, 7) search vectors.
  """
  n_f = fields.grid.shape[0]
  contacts = jnp.broadcast_to(contacts, (num, n_f, 3))
  k_rot, k_sites = jax.random.split(key)
  u = jax.random.normal(k_rot, (num, 4), contacts.dtype)
  u = u * (jnp.where(u[:, :1] < 0, -1.0, 1.0) * jax.lax.rsqrt(
      u[:, :1] ** 2 + u[:, 1:2] ** 2 + u[:, 2:3] ** 2 + u[:, 3:] ** 2))
  r = jax.random.uniform(k_sites, (n_f, num), fields.site_cdf.dtype)
  pick = jax.vmap(lambda cdf, x: jnp.searchsorted(cdf, x, side="right"))(fields.site_cdf, r)
  pick = jnp.minimum(pick, fields.site_cdf.shape[1] - 1)                      # (n_f, num)
  target = linalg.sum_leading(jnp.take_along_axis(fields.sites, pick[:, :, None], axis=1)) / n_f
  mean_c = linalg.sum_leading(jnp.moveaxis(contacts, 1, 0)) / n_f                 # (num, 3)
  moved = jax.vmap(lambda q, v: matvec3(quaternion_to_matrix(q), v))(u, mean_c)
  return jnp.concatenate([(target - moved) / POSITION_SCALE, u], axis=1)


def search_box(fields: GraspFields, problem: GraspProblem):
  """(lo, hi) (7,) bounds of the search vector: the box of every finger's reachable voxels, grown by
  the object's size plus its centre offset, for the position; [-1, 1] for the quaternion."""
  sites = np.asarray(fields.sites)
  lo, hi = sites.min(axis=(0, 1)), sites.max(axis=(0, 1))
  grow = problem.size + float(np.linalg.norm(problem.centre))
  lo, hi = (lo - grow) / POSITION_SCALE, (hi + grow) / POSITION_SCALE
  return (np.concatenate([lo, -np.ones(4)]), np.concatenate([hi, np.ones(4)]))
