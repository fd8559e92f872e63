"""A hand's links as capsules, from its MJCF collision geoms, at any configuration (MuJoCo C API).

The grasp searches penalise finger links that penetrate the object or each other; they need the
links' shapes at many stored configurations, cheaply. Each collision geom becomes a capsule, a
segment ``[a, b]`` in its body's frame with a radius:

* capsule: its own segment and radius; sphere: a point; cylinder: the capsule of the same segment
  and radius (which contains it); ellipsoid: a sphere of its largest semi-axis; box (on a moving
  finger): ``n = ceil(b / c)`` capsules along its longest axis (half extents ``a >= b >= c``), side by
  side across the middle one, of radius ``sqrt(c^2 + (b / n)^2)`` (together they contain it). Boxes
  that do not move (a palm) stay boxes (:class:`Boxes`). Other geom types (meshes, planes, height
  fields) are left out.

A geom counts as a collision geom when its ``contype`` or ``conaffinity`` is non-zero; a model with
no such geom (the bundled Shadow Hand, whose primitive geoms have collisions switched off) uses all
of its geoms. Geom pairs MuJoCo's default filter skips (same body, or parent and child body) are
skipped here too (:func:`skip_pair`).

References:
  Todorov, Erez, Tassa, "MuJoCo: a physics engine for model-based control", IROS 2012
  (geom types, contact filtering by body parent).
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from ftm_jax.errors import FtmError
from ftm_jax.hand.model import Hand
from ftm_jax.hand.mujoco_c import mj_data_at

_CAPSULE = int(mujoco.mjtGeom.mjGEOM_CAPSULE)
_SPHERE = int(mujoco.mjtGeom.mjGEOM_SPHERE)
_CYLINDER = int(mujoco.mjtGeom.mjGEOM_CYLINDER)
_BOX = int(mujoco.mjtGeom.mjGEOM_BOX)
_ELLIPSOID = int(mujoco.mjtGeom.mjGEOM_ELLIPSOID)


class Capsules(NamedTuple):
  """Capsules of some of a hand's geoms, in their bodies' frames (K of them).

  Attributes:
    geom: (K,) int geom ids.
    body: (K,) int their bodies.
    a: (K, 3) segment start in the body frame (m).
    b: (K, 3) segment end (m).
    radius: (K,) radii (m).
    tip: (K,) bool: the geom is on a finger's fingertip body.
  """
  geom: np.ndarray
  body: np.ndarray
  a: np.ndarray
  b: np.ndarray
  radius: np.ndarray
  tip: np.ndarray

  @property
  def count(self) -> int:
    return int(self.geom.shape[0])


def collision_geoms(m: mujoco.MjModel) -> np.ndarray:
  """(ngeom,) bool: the geoms that collide (``contype | conaffinity`` non-zero), or every geom if
  none does."""
  on = (np.asarray(m.geom_contype) != 0) | (np.asarray(m.geom_conaffinity) != 0)
  return on if on.any() else np.ones(m.ngeom, bool)


class Boxes(NamedTuple):
  """Box geoms in their bodies' frames (K of them).

  Attributes:
    geom: (K,) int geom ids.
    body: (K,) int their bodies.
    centre: (K, 3) centres in the body frame (m).
    rot: (K, 3, 3) box axes (columns) in the body frame.
    half: (K, 3) half extents (m).
  """
  geom: np.ndarray
  body: np.ndarray
  centre: np.ndarray
  rot: np.ndarray
  half: np.ndarray

  @property
  def count(self) -> int:
    return int(self.geom.shape[0])


def _geom_rot(m: mujoco.MjModel, g: int) -> np.ndarray:
  rot = np.zeros(9)
  mujoco.mju_quat2Mat(rot, np.asarray(m.geom_quat[g], np.float64))
  return rot.reshape(3, 3)


def _geom_capsules(m: mujoco.MjModel, g: int) -> list:
  """``[(a, b, radius), ...]`` covering geom g, in its body frame (empty for an unsupported type)."""
  t = int(m.geom_type[g])
  pos = np.array(m.geom_pos[g], np.float64)
  rot = _geom_rot(m, g)
  size = np.asarray(m.geom_size[g], np.float64)
  if t == _SPHERE:
    return [(pos, pos.copy(), float(size[0]))]
  if t in (_CAPSULE, _CYLINDER):
    half = size[1] * rot[:, 2]
    return [(pos - half, pos + half, float(size[0]))]
  if t == _BOX:
    ia, ib, ic = (int(i) for i in np.argsort(-size))
    a, b, c = size[ia], size[ib], size[ic]
    n = int(np.ceil(b / c - 1e-9))
    r = float(np.hypot(c, b / n))
    out = []
    for k in range(n):
      centre = pos + (-b + (2 * k + 1) * b / n) * rot[:, ib]
      out.append((centre - a * rot[:, ia], centre + a * rot[:, ia], r))
    return out
  if t == _ELLIPSOID:
    return [(pos, pos.copy(), float(size.max()))]
  return []


def finger_bodies(hand: Hand, name: str) -> list[int]:
  """The bodies a finger's joints move, base to tip: from the first joint's body to the tip body."""
  m = hand.mj_model
  f = hand.finger(name)
  first = int(m.jnt_bodyid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f.joint_names[0])])
  path = [int(f.tip_body)]
  while path[-1] != first:
    parent = int(m.body_parentid[path[-1]])
    if parent == path[-1]:
      raise FtmError("the fingertip body is not below the finger's first joint", finger=name)
    path.append(parent)
  return path[::-1]


def _capsules(hand: Hand, geoms, tip_bodies) -> Capsules:
  m = hand.mj_model
  rows = []
  for g in geoms:
    b = int(m.geom_bodyid[g])
    for cap in _geom_capsules(m, int(g)):
      rows.append((int(g), b, cap[0], cap[1], cap[2], b in tip_bodies))
  if not rows:
    return Capsules(np.zeros(0, int), np.zeros(0, int), np.zeros((0, 3)), np.zeros((0, 3)),
                    np.zeros(0), np.zeros(0, bool))
  g, b, a, e, r, t = zip(*rows)
  return Capsules(np.asarray(g), np.asarray(b), np.asarray(a), np.asarray(e), np.asarray(r),
                  np.asarray(t))


def finger_capsules(hand: Hand, name: str) -> Capsules:
  """The collision capsules of a finger's moving bodies (:func:`finger_bodies`).

  Raises:
    FtmError: the finger has no collision geom of a supported type.
  """
  m = hand.mj_model
  bodies = set(finger_bodies(hand, name))
  on = collision_geoms(m)
  geoms = [g for g in range(m.ngeom) if on[g] and int(m.geom_bodyid[g]) in bodies]
  caps = _capsules(hand, geoms, {int(hand.finger(name).tip_body)})
  if caps.count == 0:
    raise FtmError("no collision geom (capsule, sphere, cylinder, box, ellipsoid) on the finger's "
                   "bodies", finger=name)
  return caps


def static_geoms(hand: Hand, moving) -> tuple[Capsules, Boxes]:
  """The collision geoms of every body not moved by the fingers in ``moving`` (the palm and the
  other fingers, which stay at ``hand.qpos0``): boxes as :class:`Boxes`, the rest as capsules
  (``tip`` marks none)."""
  m = hand.mj_model
  skip = set()
  for n in moving:
    skip.update(finger_bodies(hand, n))
  on = collision_geoms(m)
  geoms = [g for g in range(m.ngeom) if on[g] and int(m.geom_bodyid[g]) not in skip
           and int(m.geom_bodyid[g]) != 0]
  boxes = [g for g in geoms if int(m.geom_type[g]) == _BOX]
  caps = _capsules(hand, [g for g in geoms if g not in boxes], set())
  bx = Boxes(np.asarray(boxes, int), np.asarray([int(m.geom_bodyid[g]) for g in boxes], int),
             np.asarray([m.geom_pos[g] for g in boxes], np.float64).reshape(-1, 3),
             np.asarray([_geom_rot(m, g) for g in boxes]).reshape(-1, 3, 3),
             np.asarray([m.geom_size[g] for g in boxes], np.float64).reshape(-1, 3))
  return caps, bx


def box_poses(hand: Hand, boxes: Boxes, q: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
  """Hand-frame centres (K, 3) and axes (K, 3, 3) of boxes with the fingers at ``q``."""
  d = mj_data_at(hand, q or {})
  rot, org = np.asarray(hand.frame_rotation), np.asarray(hand.frame_origin)
  xr = d.xmat[boxes.body].reshape(-1, 3, 3)
  centre = np.einsum("kij,kj->ki", xr, boxes.centre) + d.xpos[boxes.body]
  axes = np.einsum("kij,kjl->kil", xr, boxes.rot)
  return (centre - org) @ rot, np.einsum("ji,kjl->kil", rot, axes)


def skip_pair(m: mujoco.MjModel, body_a: int, body_b: int) -> bool:
  """MuJoCo's default contact filter: no contacts within a body or between a parent and its child
  (for a child of the world both bodies must be non-world)."""
  if body_a == body_b:
    return True
  pa, pb = int(m.body_parentid[body_a]), int(m.body_parentid[body_b])
  return (pa == body_b and body_b != 0) or (pb == body_a and body_a != 0)


def capsule_endpoints(hand: Hand, caps: Capsules, q: dict | None = None) -> np.ndarray:
  """(K, 2, 3) hand-frame segment ends of the capsules with the fingers at ``q`` (finger name ->
  configuration; the other joints at ``hand.qpos0``)."""
  d = mj_data_at(hand, q or {})
  return _ends(hand, caps, d)


def _ends(hand: Hand, caps: Capsules, d) -> np.ndarray:
  rot, org = np.asarray(hand.frame_rotation), np.asarray(hand.frame_origin)
  xr = d.xmat[caps.body].reshape(-1, 3, 3)
  xp = d.xpos[caps.body]
  a = np.einsum("kij,kj->ki", xr, caps.a) + xp
  b = np.einsum("kij,kj->ki", xr, caps.b) + xp
  return (np.stack([a, b], axis=1) - org) @ rot


def capsules_at(hand: Hand, name: str, caps: Capsules, qs) -> np.ndarray:
  """(B, K, 2, 3) hand-frame segment ends of a finger's capsules at B configurations (B, m), by
  ``mj_kinematics`` per configuration (the other joints at ``hand.qpos0``)."""
  qs = np.asarray(qs, np.float64)
  f = hand.finger(name)
  m = hand.mj_model
  d = mujoco.MjData(m)
  d.qpos[:] = hand.qpos0
  adr = f.qpos_adr
  out = np.empty((qs.shape[0], caps.count, 2, 3))
  for i, qi in enumerate(qs):
    d.qpos[adr] = qi
    mujoco.mj_kinematics(m, d)
    out[i] = _ends(hand, caps, d)
  return out


def tip_depth(hand: Hand, name: str, caps: Capsules | None = None) -> float:
  """Depth (m) of a finger's fingertip point inside its own fingertip-body capsules: how far they
  reach past the point a contact is made at (0 when the fingertip ends its last capsule, as in the
  bundled hand; 3 mm in the Menagerie Shadow Hand)."""
  caps = finger_capsules(hand, name) if caps is None else caps
  tip = hand.finger(name).tip_offset
  depth = 0.0
  for a, b, r, t in zip(caps.a, caps.b, caps.radius, caps.tip):
    if t:
      ab = b - a
      s = 0.0 if ab @ ab == 0 else float(np.clip((tip - a) @ ab / (ab @ ab), 0.0, 1.0))
      depth = max(depth, float(r - np.linalg.norm(a + s * ab - tip)))
  return depth
