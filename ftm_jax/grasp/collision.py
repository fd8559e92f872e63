"""Collision penalties of the grasp searches: finger links at the map's stored poses as capsules,
against the object and against each other.

Every link of a grasping finger is a capsule (:mod:`ftm_jax.hand.links`) whose segment ends at the
stored configuration of the contact's voxel are precomputed per voxel
(:func:`ftm_jax.grasp.fields.hand_fields_for`); the palm and the fingers that do not grasp stay at
the hand's reference configuration (static capsules). For a pose of the object:

* object penetration of a capsule ``(a, b, r)``: ``depth = r - min_t sdf(x_t)`` over
  :data:`SAMPLES` points ``x_t`` evenly spaced on the segment, in the object frame
  (:func:`ftm_jax.grasp.objects.sdf`; exact at the ends, and along the whole segment for a flat face);
* penetration of two capsules: ``r_1 + r_2 - dist(segment_1, segment_2)``, the segment
  distance in closed form (:func:`segment_distance`), for every pair of links of two different
  grasping fingers and every pair of a grasping finger's link and a static link (MuJoCo's filter:
  not a parent and its child).

(Depths are signed: negative is a gap.) A penetration counts against the grasp beyond its allowance: ``tolerance`` for every pair but the
contacting fingertip's own geoms against the object, which touch it by design and are allowed
``contact_tolerance`` beyond the depth of the fingertip point inside them (0 for the bundled hand,
whose fingertip site ends its distal capsule; 3 mm for the Menagerie hand, whose site lies inside
it). The penalty the searches subtract is ``weight * sum(excess) / voxel_size``; a pose with any
excess is not feasible. Verification measures the same with MuJoCo's own collision detection at the
IK solution (:func:`ftm_jax.grasp.scene.collisions`).

References:
  Ericson, "Real-Time Collision Detection", Morgan Kaufmann 2005, Sec. 5.1.9 (closest points of two
  segments).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from ftm_jax.grasp import objects as go

#: Points sampled on a capsule's segment for its object penetration.
SAMPLES = 5
#: Default penetration allowed of any pair (m).
TOLERANCE = 1e-3
#: Default penetration allowed of a contacting fingertip's geoms into the object beyond the
#: fingertip point's own depth in them (m).
CONTACT_TOLERANCE = 3e-3


class Penetration(NamedTuple):
  """Signed penetration depths of one pose (m; negative: a gap; pairs not tested: -1).

  Attributes:
    object: (n_f, K) each grasping finger's links into the object.
    static_object: (S,) each static link into the object.
    fingers: (n_f, n_f, K, K) links of finger i against links of finger j (upper triangle i < j;
      the other entries are filled by the caller, e.g. -1 in :mod:`ftm_jax.grasp.score`).
    static: (n_f, K, S) finger links against static links.
    boxes: (n_f, K, B) finger links against static boxes.
    box_object: (B,) the object into static boxes.
    excess: () sum of every depth beyond its allowance.
  """
  object: jnp.ndarray
  static_object: jnp.ndarray
  fingers: jnp.ndarray
  static: jnp.ndarray
  boxes: jnp.ndarray
  box_object: jnp.ndarray
  excess: jnp.ndarray


def _dot(a, b):
  return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def segment_distance(p1, q1, p2, q2):
  """Distance between segments ``[p1, q1]`` and ``[p2, q2]`` (..., 3), broadcasting.

  The closest points by Ericson's clamped solution of the 2x2 normal equations (degenerate
  segments, points, and parallel segments included).
  """
  d1, d2, r = q1 - p1, q2 - p2, p1 - p2
  a, e = _dot(d1, d1), _dot(d2, d2)
  b, c, f = _dot(d1, d2), _dot(d1, r), _dot(d2, r)
  tiny = 1e-20
  a_small, e_small = a <= tiny, e <= tiny
  a_s, e_s = jnp.where(a_small, 1.0, a), jnp.where(e_small, 1.0, e)
  denom = a * e - b * b
  ok = denom > 1e-12 * a * e
  s = jnp.where(ok, jnp.clip((b * f - c * e) / jnp.where(ok, denom, 1.0), 0.0, 1.0), 0.0)
  t = (b * s + f) / e_s
  s_lo = jnp.clip(-c / a_s, 0.0, 1.0)
  s_hi = jnp.clip((b - c) / a_s, 0.0, 1.0)
  s = jnp.where(t < 0, s_lo, jnp.where(t > 1, s_hi, s))
  t = jnp.clip(t, 0.0, 1.0)
  s, t = jnp.where(e_small, s_lo, s), jnp.where(e_small, 0.0, t)
  t = jnp.where(a_small, jnp.where(e_small, 0.0, jnp.clip(f / e_s, 0.0, 1.0)), t)
  s = jnp.where(a_small, 0.0, s)
  dvec = (p1 + s[..., None] * d1) - (p2 + t[..., None] * d2)
  return jnp.sqrt(_dot(dvec, dvec) + 1e-30)


def object_depth(shape: go.Shape, rot, pos, ends, radius):
  """Penetration depth (K,) of capsules into the object.

  Args:
    shape: the object's shape.
    rot: (3, 3) object-to-hand rotation.
    pos: (3,) object centre in the hand frame.
    ends: (K, 2, 3) hand-frame segment ends.
    radius: (K,) radii.

  Returns:
    ``r - min_t sdf`` per capsule (m): the penetration depth where positive, minus the clearance
    where negative.
  """
  t = jnp.linspace(0.0, 1.0, SAMPLES, dtype=ends.dtype)
  pts = ends[:, :1] + t[None, :, None] * (ends[:, 1:] - ends[:, :1])    # (K, S, 3) hand frame
  local = (pts - pos) @ rot                                               # object frame
  d = jnp.min(go.sdf(shape, local), axis=1)
  return radius - d


def box_depth(ends, radius, centre, rot, half):
  """Signed penetration depths (K, B) of capsules into boxes (hand-frame centres (B, 3), axes
  (B, 3, 3), half extents (B, 3)): ``r - min_t sdf_box(x_t)`` over :data:`SAMPLES` points of each
  segment (negative: a gap)."""
  t = jnp.linspace(0.0, 1.0, SAMPLES, dtype=ends.dtype)
  pts = ends[:, :1] + t[None, :, None] * (ends[:, 1:] - ends[:, :1])    # (K, S, 3)
  local = jnp.einsum("kbsj,bji->kbsi", pts[:, None] - centre[None, :, None], rot)  # box frames
  d = jnp.min(go.box_sdf(half[None, :, None], local), axis=2)           # (K, B)
  return radius[:, None] - d


def object_box_depth(shape: go.Shape, rot, pos, centre, box_rot, half):
  """Signed penetration depth (B,) of the object into boxes: ``-min sdf`` of the object over each
  box's 27 points ``centre + R (s * half)``, ``s in {-1, 0, 1}^3`` (corners, edge and face centres,
  centre)."""
  s = jnp.asarray(np.stack(np.meshgrid(*([[-1.0, 0.0, 1.0]] * 3), indexing="ij"),
                           -1).reshape(-1, 3), half.dtype)              # (27, 3)
  pts = centre[:, None] + jnp.einsum("bij,bsj->bsi", box_rot, s[None] * half[:, None])
  d = jnp.min(go.sdf(shape, (pts - pos) @ rot), axis=1)
  return -d


def pair_depth(ends_a, ra, ends_b, rb):
  """Signed penetration depths (Ka, Kb) of every capsule of one set against every one of another,
  ``r_a + r_b - dist`` (negative: a gap)."""
  dist = segment_distance(ends_a[:, None, 0], ends_a[:, None, 1], ends_b[None, :, 0],
                          ends_b[None, :, 1])
  return ra[:, None] + rb[None, :] - dist
