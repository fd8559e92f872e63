"""The score the grasp searches maximise, and eqs. 32-33 of one pose.

    score = Q_log                                            (the quality, below)
            - reach  * sum_i dist_i / h_i                    (pulls contacts into the reachable set)
            - constraint * sum_i relu(margin * size - g_i) / h_i   (pulls eq. 33 back in)
            - collision * excess / h                         (links into the object, each other)
            - norm * (|u|^2 - 1)^2

with the quality (:class:`Objective`)

* ``quality="ftm"`` (the paper's): ``Q_log = sum_i log(FtM_i + floor_i)``, the log of eq. 32;
* ``quality="wrench"``: ``Q_log = log(Q + floor_Q)`` with ``Q`` the wrench quality of the contacts
  at the voxels' stored poses (:mod:`ftm_jax.grasp.wrench`), here its closed-form support-function
  estimate ``min_{u in U} h_W(u)`` over the directions the search passes (a fixed set and its
  tracked ones, :mod:`ftm_jax.grasp.support`); inward normals from the object's surface.

``floor_i`` is ``FLOOR`` times finger i's largest FtM (a tiny value: inside the workspace the score is
the log objective to within ``floor / FtM``); ``dist_i`` the distance from the contact to finger i's
reachable set (:mod:`ftm_jax.grasp.fields`); ``h_i`` the voxel size; ``g_i`` the eq. 33 value
``d0_i . (x_o - x_f(i))``; ``size`` the object's size (the largest distance of a contact from its
centre); ``excess`` the collision penetration beyond its allowance (:mod:`ftm_jax.grasp.collision`,
only with ``Objective(collisions=True)`` and a hand's :class:`~ftm_jax.grasp.fields.HandFields`).
A pose is *feasible* when every contact lies in a reachable voxel of its finger, every eq. 33 value
is > :data:`FEASIBLE_TOL` times the object size (robust to rounding), the quality is > 0 (eq. 32's
product, or Q) and, with collisions, no penetration exceeds its allowance.

References:
  Li et al. 2024, Sec. V, eqs. 32-33.
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from ftm_jax.geometry import linalg
from ftm_jax.geometry import zonotope as zt
from ftm_jax.grasp import collision as gc
from ftm_jax.grasp import objects as go
from ftm_jax.grasp import support as gsup
from ftm_jax.grasp import wrench as gw
from ftm_jax.grasp.fields import GraspFields, HandFields, interpolate, voxel_rows
from ftm_jax.grasp.rotations import (DIM, POSITION_SCALE, contact_points, matvec3,
                                     quaternion_to_matrix)

QUALITIES = ("ftm", "wrench")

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
    collision: weight of ``excess / h``, the collision penetration beyond its allowance in voxels
      (used only with collisions on).
  """
  reach: float = 1.0
  constraint: float = 2.0
  margin: float = FEASIBLE_TOL
  norm: float = 0.1
  collision: float = 1.0


class Objective(NamedTuple):
  """What the score measures (static: hashable, part of a compiled program's key).

  Attributes:
    quality: ``"ftm"`` (eq. 32, the paper's) or ``"wrench"`` (the wrench quality).
    shape: the object's shape (object collisions; None: none).
    friction: contact friction coefficient mu.
    edges: friction-pyramid edges k.
    torque_scale: L (m) of the wrench quality.
    floor: ``floor_Q`` (N) under the wrench quality's log.
    collisions: whether the collision penalties and checks are on (needs :class:`HandFields`).
    tolerance: penetration allowed of any pair (m).
    contact_tolerance: penetration of a contacting fingertip's geoms into the object allowed beyond
      the fingertip point's own depth in them (m).
    clearance: subtracted from every allowance in the search (a quarter of it from the contacting
      fingertips') (m): the links are those of the voxels' stored poses moved onto the contacts,
      and the poses verification solves for differ from them by up to a voxel's motion of the tips
      (the fingertips keep nearly their orientation to the surface), so the search keeps this much
      more room (default: half the voxel size).
  """
  quality: str = "ftm"
  shape: go.Shape | None = None
  friction: float = 0.5
  edges: int = gw.PYRAMID_EDGES
  torque_scale: float = 0.025
  floor: float = 0.01
  collisions: bool = False
  tolerance: float = gc.TOLERANCE
  contact_tolerance: float = gc.CONTACT_TOLERANCE
  clearance: float = 0.0


class Evaluation(NamedTuple):
  """One pose evaluated (every field for one search vector; a leading batch under ``vmap``).

  Attributes:
    score: the penalised log objective the searches maximise.
    log_objective: ``sum_i log(FtM_i + floor_i)`` (with ``quality="wrench"``: the log of the
      wrench quality).
    objective: eq. 32, ``prod_i FtM_i`` where feasible, else 0 (with ``quality="wrench"``: the
      wrench quality).
    ftm: (n_f,) interpolated FtM at each finger's contact (N).
    margins: (n_f,) eq. 33 values ``d0_i . (x_o - x_f(i))`` (m).
    distance: (n_f,) distance of each contact to its finger's reachable set (m).
    feasible: every contact in a reachable voxel, every margin > ``FEASIBLE_TOL * size``, quality
      > 0, no collision beyond its allowance (with collisions on).
    reachable: (n_f,) bool: each contact lies in a reachable voxel of its finger.
    eq32: eq. 32, ``prod_i FtM_i`` (whatever the quality).
    quality: the wrench quality estimate Q (N; 0 with ``quality="ftm"``).
    excess: collision penetration beyond the allowances (m; 0 with collisions off).
    sets: the contacts' :class:`~ftm_jax.grasp.support.ContactSets` (``quality="wrench"``), else
      None.
  """
  score: jnp.ndarray
  log_objective: jnp.ndarray
  objective: jnp.ndarray
  ftm: jnp.ndarray
  margins: jnp.ndarray
  distance: jnp.ndarray
  feasible: jnp.ndarray
  reachable: jnp.ndarray
  eq32: jnp.ndarray
  quality: jnp.ndarray
  excess: jnp.ndarray
  sets: object = None


def _dot3(a, b):
  """``a . b`` for (..., 3) arrays as explicit adds (see :func:`ftm_jax.grasp.rotations.matvec3`)."""
  return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def contact_sets(fields: GraspFields, hand: HandFields, pts, inward, x_o, objective: Objective):
  """The :class:`~ftm_jax.grasp.support.ContactSets` of hand-frame contacts ``pts`` (n_f, 3) with
  inward normals, at the stored poses of their voxels (a finger outside its reachable set applies
  no force)."""
  rows, reach = voxel_rows(hand, fields, pts)
  take = lambda a: jnp.stack([a[i, rows[i]] for i in range(pts.shape[0])])
  zono = zt.Zonotope(take(hand.centre), take(hand.generators))
  ok = take(hand.ok) & reach
  return gsup.contact_sets(pts, inward, x_o, objective.torque_scale, zono, ok,
                           objective.friction, objective.edges), rows


def finger_links(hand: HandFields, rows, pts):
  """(n_f, K, 2, 3) capsule ends of the grasping fingers at their voxels' stored poses, moved onto
  the contacts ``pts`` (n_f, 3): each end ``x`` by ``w(x) (p - tip)``, ``tip`` the stored pose's
  fingertip and ``w = |x - base| / |tip - base|`` clipped to [0, 1] (the fingertip body follows the
  contact, the links between it and the finger's base in proportion; a first-order stand-in for the
  IK that verification solves)."""
  out = []
  for i in range(rows.shape[0]):
    e = hand.ends[i, rows[i]]
    tip = hand.tips[i, rows[i]]
    base = hand.base[i]
    reach = jnp.sqrt(jnp.sum((tip - base) ** 2) + 1e-30)
    w = jnp.clip(jnp.sqrt(jnp.sum((e - base) ** 2, axis=-1) + 1e-30) / reach, 0.0, 1.0)
    out.append(e + w[..., None] * (pts[i] - tip))
  return jnp.stack(out)


def penetration(fields: GraspFields, hand: HandFields, rows, rot, x_o, objective: Objective, pts):
  """Collision penetration beyond its allowances (m) of the grasping fingers' links at the stored
  poses of the contacts' voxels (``rows`` (n_f,)) moved onto the contacts ``pts``
  (:func:`finger_links`), the object at rotation ``rot`` and centre ``x_o``: a
  :class:`~ftm_jax.grasp.collision.Penetration` (signed depths, -1 m where a pair is not tested;
  ``excess`` sums ``max(0, depth - allowance)``, the allowances less the clearance, a quarter of it
  for a contacting fingertip and the object)."""
  n_f = rows.shape[0]
  ends = finger_links(hand, rows, pts)                                   # (n_f, K, 2, 3)
  tol = objective.tolerance - objective.clearance
  off = jnp.asarray(-1.0, ends.dtype)
  if objective.shape is not None:
    obj = jax.vmap(lambda e, r: gc.object_depth(objective.shape, rot, x_o, e, r))(
        ends, hand.radius)
    obj = jnp.where(hand.valid, obj, off)
    allowed = jnp.where(hand.tip, hand.allowance[:, None] + objective.contact_tolerance
                        - 0.25 * objective.clearance, tol)
    st_obj = gc.object_depth(objective.shape, rot, x_o, hand.static_ends, hand.static_radius)
    bx_obj = gc.object_box_depth(objective.shape, rot, x_o, hand.box_centre, hand.box_rot,
                                 hand.box_half)
    excess = (jnp.sum(jax.nn.relu(obj - allowed)) + jnp.sum(jax.nn.relu(st_obj - tol))
              + jnp.sum(jax.nn.relu(bx_obj - tol)))
  else:
    obj = jnp.full(hand.radius.shape, off)
    st_obj = jnp.full(hand.static_radius.shape, off)
    bx_obj = jnp.full(hand.box_half.shape[:1], off)
    excess = jnp.zeros((), ends.dtype)
  k = ends.shape[1]
  fingers = jnp.full((n_f, n_f, k, k), off)
  for i in range(n_f):
    for j in range(i + 1, n_f):
      d = gc.pair_depth(ends[i], hand.radius[i], ends[j], hand.radius[j])
      d = jnp.where(hand.finger_pair[i, j], d, off)
      fingers = fingers.at[i, j].set(d)
      excess = excess + jnp.sum(jax.nn.relu(d - tol))
  static = jax.vmap(lambda e, r, m: jnp.where(
      m, gc.pair_depth(e, r, hand.static_ends, hand.static_radius), off))(
      ends, hand.radius, hand.static_pair)
  boxes = jax.vmap(lambda e, r, m: jnp.where(
      m, gc.box_depth(e, r, hand.box_centre, hand.box_rot, hand.box_half), off))(
      ends, hand.radius, hand.box_pair)
  excess = excess + jnp.sum(jax.nn.relu(static - tol)) + jnp.sum(jax.nn.relu(boxes - tol))
  return gc.Penetration(obj, st_obj, fingers, static, boxes, bx_obj, excess)


def evaluate(fields: GraspFields, contacts, centre, size, z, weights: Weights = Weights(), *,
             tol: float = FEASIBLE_TOL, objective: Objective = Objective(),
             hand: HandFields | None = None, normals=None, directions=None) -> Evaluation:
  """The search score and eqs. 32-33 of one search vector (pure; jit/vmap/grad-able in ``z``).

  Args:
    fields: the fingers' :class:`GraspFields`.
    contacts: (n_f, 3) the object-frame contact of each finger (the assignment applied).
    centre: (3,) object centre, object frame.
    size: object size (m), scales eq. 33's margin.
    z: (7,) search vector.
    weights: penalty weights.
    tol: eq. 33 counts as satisfied for margins above ``tol * size``.
    objective: the quality and the collision settings (static).
    hand: the :class:`HandFields` (needed for ``quality="wrench"`` and collisions).
    normals: (n_f, 3) object-frame *outward* surface normals at the contacts (``"wrench"``).
    directions: (D, 6) wrench directions of the quality estimate (``"wrench"``).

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
  base = linalg.prod_leading(inside.astype(ftm.dtype)) * linalg.prod_leading(
      (marg > tol * size).astype(ftm.dtype)) > 0.5
  zero = jnp.zeros((), ftm.dtype)
  excess, quality, sets = zero, zero, None
  if objective.quality not in QUALITIES:
    raise ValueError(f"quality must be one of {QUALITIES}, got {objective.quality!r}")
  needs_hand = objective.quality == "wrench" or objective.collisions
  if needs_hand and hand is None:
    raise ValueError("the wrench quality and the collision penalties need the hand's fields")
  if needs_hand:
    rot = quaternion_to_matrix(z[3:])
    rows = voxel_rows(hand, fields, pts)[0]
    if objective.quality == "wrench":
      inward = -jnp.stack([matvec3(rot, normals[i]) for i in range(normals.shape[0])])
      sets, rows = contact_sets(fields, hand, pts, inward, x_o, objective)
      quality, _, _ = gsup.support_quality(sets, directions)
    if objective.collisions:
      excess = penetration(fields, hand, rows, rot, x_o, objective, pts).excess
      pen = pen + weights.collision * excess / jnp.min(h)
  if objective.quality == "wrench":
    q_log = jnp.log(quality + objective.floor)
    value, good = quality, quality > 0
  else:
    q_log, value, good = log_obj, prod, prod > 0
  feasible = base & good & (excess <= 0)
  return Evaluation(q_log - pen, q_log, jnp.where(feasible, value, 0.0), ftm, marg, dist,
                    feasible, inside, prod, quality, excess, sets)
