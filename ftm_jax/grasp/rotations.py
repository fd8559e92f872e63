"""Object poses and the search vector of the grasp searches.

A rotation vector (the paper's ``phi_o``) is singular at angle 2 pi (and its gradient ill-conditioned
near pi), so the searches use ``z = (x / POSITION_SCALE, u)`` in R^7: the object frame's origin in
units of :data:`POSITION_SCALE` and an *unnormalised* quaternion ``u``, normalised inside
(``R(u / |u|)``). That map from R^4 \\ {0} onto SO(3) is smooth and has no singular orientation; a
weak penalty ``(|u|^2 - 1)^2`` (:mod:`ftm_jax.grasp.score`) keeps ``|u|`` near 1 so the step size in
angle stays fixed. Results come back as :class:`ObjectPose` (unit quaternion, rotation vector on
demand).

References:
  Zhou, Barnes, Lu, Yang, Li, "On the continuity of rotation representations in neural networks",
  CVPR 2019 (why 3-parameter rotations are a poor search space).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from ftm_jax.grasp.problem import GraspProblem

#: Unit of the position part of the search vector (m): one unit of ``z[:3]`` is 5 cm, so one Adam
#: step of the same size moves the object ~ as far (in units of its size) as it turns it.
POSITION_SCALE = 0.05
#: Dimension of the search vector ``z``.
DIM = 7

class ObjectPose(NamedTuple):
  """An object pose in the hand frame.

  Attributes:
    position: (3,) the object frame's origin in the hand frame (m).
    quaternion: (4,) unit quaternion ``(w, x, y, z)``, ``w >= 0``, object frame -> hand frame.
  """
  position: np.ndarray
  quaternion: np.ndarray

  def rotation_matrix(self) -> np.ndarray:
    return np.asarray(quaternion_to_matrix(jnp.asarray(self.quaternion)), np.float64)

  def rotation_vector(self) -> np.ndarray:
    """``phi_o`` of the paper: axis times angle (rad), angle in [0, pi]."""
    return quaternion_to_rotation_vector(self.quaternion)

  def centre(self, problem: GraspProblem) -> np.ndarray:
    """``x_o``: the object centre in the hand frame."""
    return self.position + self.rotation_matrix() @ np.asarray(problem.centre)

  def s_o(self, problem: GraspProblem) -> np.ndarray:
    """The paper's ``s_o = (x_o, phi_o)`` (6,)."""
    return np.concatenate([self.centre(problem), self.rotation_vector()])

  def transform(self, points) -> np.ndarray:
    """Object-frame points (..., 3) in the hand frame."""
    return np.asarray(points) @ self.rotation_matrix().T + self.position


def quaternion_to_matrix(u):
  """Rotation matrix of ``u / |u|`` for a (4,) quaternion ``(w, x, y, z)`` of any nonzero norm.

  Uses ``R = I + 2 (w [v]x + [v]x^2) / |u|^2``: smooth on R^4 \\ {0}, no square root.
  """
  w, x, y, z = u[0], u[1], u[2], u[3]
  s = 2.0 / jnp.maximum(w * w + x * x + y * y + z * z, 1e-12)
  return jnp.stack([
      jnp.stack([1 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)]),
      jnp.stack([s * (x * y + w * z), 1 - s * (x * x + z * z), s * (y * z - w * x)]),
      jnp.stack([s * (x * z - w * y), s * (y * z + w * x), 1 - s * (x * x + y * y)]),
  ])


def quaternion_to_rotation_vector(q) -> np.ndarray:
  q = np.asarray(q, np.float64)
  q = q / np.linalg.norm(q)
  if q[0] < 0:
    q = -q
  v = q[1:]
  s = np.linalg.norm(v)
  if s < 1e-12:
    return 2.0 * v
  return (2.0 * math.atan2(s, q[0]) / s) * v


def rotation_vector_to_quaternion(phi) -> np.ndarray:
  phi = np.asarray(phi, np.float64)
  ang = np.linalg.norm(phi)
  if ang < 1e-12:
    return np.array([1.0, *(phi / 2.0)])
  return np.concatenate([[math.cos(ang / 2)], math.sin(ang / 2) * phi / ang])


def params_to_pose(z) -> ObjectPose:
  """The :class:`ObjectPose` of a search vector ``z`` (7,)."""
  z = np.asarray(z, np.float64)
  q = z[3:] / np.linalg.norm(z[3:])
  if q[0] < 0:
    q = -q
  return ObjectPose(z[:3] * POSITION_SCALE, q)


def pose_to_params(pose: ObjectPose) -> np.ndarray:
  """The search vector (7,) of a pose."""
  return np.concatenate([np.asarray(pose.position) / POSITION_SCALE, np.asarray(pose.quaternion)])


def matvec3(m, v):
  """``m @ v`` for a (3, 3) matrix and (3,) vector as explicit adds (XLA:CPU miscompiles some fused
  multiply-reduces at large batch: see :func:`ftm_jax.geometry.linalg.sum_leading`)."""
  return m[:, 0] * v[0] + m[:, 1] * v[1] + m[:, 2] * v[2]


def contact_points(z, contacts):
  """Hand-frame contact points (n, 3) of object-frame ``contacts`` (n, 3) at search vector ``z``."""
  rot = quaternion_to_matrix(z[3:])
  pos = z[:3] * POSITION_SCALE
  return jnp.stack([matvec3(rot, contacts[i]) + pos for i in range(contacts.shape[0])])
