"""Fingertip positions, point Jacobians, mass matrices and gravity torques of the finger chains, from
the MJX model's arrays, at one configuration (vmap it for a batch).

MJX's ``kinematics``, ``com_pos``, ``crb``, ``full_m`` and ``jac`` place every body of the model and
return the whole (nv, nv) mass matrix and (nv, 3) point Jacobians. A finger's metrics need its tip,
its Jacobian on its own dofs and the block of M on them. This module computes exactly those, for
only the bodies the chains involve:

* body poses (MuJoCo's ``mj_kinematics``): ``x_b = x_p + R_p pos_b``, ``R_b = R_p R(quat_b)``, then
  per joint a hinge rotates about its anchor by ``q - qpos0`` (``R_b <- R_b R(axis, q - qpos0)``,
  ``x_b <- anchor - R_b jnt_pos``), a slide moves ``x_b`` along its axis;
* the point Jacobian column of a dof on the tip's path: ``a x (p - anchor)`` (hinge) or ``a``
  (slide);
* the mass matrix from composite inertias: for dofs i, j with j's body in the subtree of i's (j the
  deeper), about ``o`` = j's anchor, with ``M_s``, ``h = sum m_b (c_b - o)`` and
  ``K = sum I_b + m_b (|r_b|^2 I - r_b r_b^T)`` over the bodies b of j's subtree,

  ``M_ij = M_s v_i.v_j + v_i.(w_j x h) + v_j.(w_i x h) + w_i^T K w_j``

  with ``(w, v)`` a dof's angular velocity and the velocity it gives the point ``o``; plus the
  armature on the diagonal (MuJoCo's ``mj_crb``, term by term);
* the gravity torque at zero velocity (``qfrc_bias`` of ``mj_rne``): ``G_i = -g.(w_i x h_i +
  M_i v_i)`` over dof i's own subtree.

:func:`supported` says when it applies: every body on the paths and in the chains' subtrees moves
only by hinge and slide joints (free and ball joints elsewhere in the model are ignored). Results
equal the C API's (``tests/hand/test_rigid.py``). Differentiable in q and in the model's arrays.

References:
  Featherstone, "Rigid Body Dynamics Algorithms", 2008, Ch. 6 (composite rigid bodies); MuJoCo
  documentation, "Computation" (``mj_kinematics``, ``mj_crb``, ``mj_rne``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from ftm_jax.geometry import vec3

SLIDE, HINGE = 2, 3  # mjJNTSLIDE, mjJNTHINGE
_GRAVITY_BIT = 128  # mjDSBL_GRAVITY


class ChainTerms(NamedTuple):
  """One chain's terms at one configuration.

  Attributes:
    tip: (3,) fingertip in world (m).
    jac: (3, m) translational Jacobian on the chain's dofs.
    mass: (m, m) the block of the mass matrix on them (armature included), or None.
    gravity: (m,) gravity torque ``G(q)`` on them, or None.
  """
  tip: jnp.ndarray
  jac: jnp.ndarray
  mass: jnp.ndarray | None
  gravity: jnp.ndarray | None


def ancestors(parent, b: int) -> list[int]:
  """Body b and its ancestors up to, not including, the world: [b, parent(b), ...] (``parent``:
  MuJoCo's ``body_parentid``)."""
  out = []
  while b > 0:
    out.append(b)
    b = int(parent[b])
  return out


def _subtree(parent, b: int) -> list[int]:
  """Body b and its descendants (MuJoCo numbers a child after its parent)."""
  inside = {b}
  for c in range(b + 1, len(parent)):
    if int(parent[c]) in inside:
      inside.add(c)
  return sorted(inside)


def _dof_bodies(mx, dofs) -> list[int]:
  return [int(mx.jnt_bodyid[int(mx.dof_jntid[d])]) for d in dofs]


def bodies(mx, chains, extra=()) -> tuple[int, ...]:
  """The bodies whose poses the chains' terms need: the tips' paths and the subtrees of the chains'
  dof bodies, with the ``extra`` bodies (e.g. a tendon's sites') and their paths; sorted (a parent
  before its children)."""
  parent = np.asarray(mx.body_parentid)
  need = set()
  for b in extra:
    need.update(ancestors(parent, int(b)))
  for f in chains:
    need.update(ancestors(parent, f.tip_body))
    for b in _dof_bodies(mx, f.dof_adr):
      for s in _subtree(parent, b):
        need.update(ancestors(parent, s))
  return tuple(sorted(need))


def supported(mx, chains, extra=()) -> str | None:
  """Why :func:`body_poses` of :func:`bodies` (and so :func:`chain_terms`) does not apply to the
  chains of an MJX (or MuJoCo) model, or None.

  Args:
    mx: MJX model (or ``mujoco.MjModel``: only its integer structure is read).
    chains: the :class:`~ftm_jax.hand.chain.FingerChain` s.
    extra: further bodies whose poses are wanted (see :func:`bodies`).

  Returns:
    None when it applies; else a sentence.
  """
  jtype = np.asarray(mx.jnt_type)
  for b in bodies(mx, chains, extra):
    start, num = int(mx.body_jntadr[b]), int(mx.body_jntnum[b])
    for j in range(start, start + num):
      if int(jtype[j]) not in (SLIDE, HINGE):
        return f"body {b} moves by a free or ball joint (joint {j})"
  return None


# Poses are (3,) and (3, 3) array ops; the dynamics take their entries as 3-tuples and rows of
# scalars (:mod:`ftm_jax.geometry.vec3`), and only the outputs are stacked, by one concatenate.


def quat_mats(q):
  """Rotation matrices (n, 3, 3) of unit quaternions (n, 4) (w, x, y, z), as one array op."""
  w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
  return jnp.stack([
      jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
      jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
      jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


class _Joints(NamedTuple):
  """Per joint, the arrays of Rodrigues' formula ``R = c I + s K + (1 - c) a a^T`` (MuJoCo's
  ``mju_axisAngle2Quat``): K (njnt, 3, 3) the cross-product matrix of the axis, O its outer
  product."""
  skew: jnp.ndarray
  outer: jnp.ndarray


def _joint_arrays(mx) -> _Joints:
  a = mx.jnt_axis
  zero = jnp.zeros_like(a[:, 0])
  skew = jnp.stack([jnp.stack([zero, -a[:, 2], a[:, 1]], -1),
                    jnp.stack([a[:, 2], zero, -a[:, 0]], -1),
                    jnp.stack([-a[:, 1], a[:, 0], zero], -1)], -2)
  return _Joints(skew, a[:, :, None] * a[:, None, :])


def _axis_angle(joints: _Joints, j: int, angle):
  """Rotation matrix (3, 3) about joint j's axis by ``angle``."""
  c, s = jnp.cos(angle), jnp.sin(angle)
  return c * jnp.eye(3, dtype=c.dtype) + s * joints.skew[j] + (1 - c) * joints.outer[j]


class Poses(NamedTuple):
  """World poses of some bodies and the axes of their dofs at one configuration (MuJoCo's
  ``mj_kinematics``: ``xpos``, ``xmat``, ``xaxis``, ``xanchor``).

  Attributes:
    xpos: body id -> (3,) position (m); the world body 0 included.
    xmat: body id -> (3, 3) orientation.
    axis: dof id -> (3,) joint axis in world.
    anchor: dof id -> (3,) joint anchor in world (m).
  """
  xpos: dict
  xmat: dict
  axis: dict
  anchor: dict


def body_poses(mx, need, joint_value) -> Poses:
  """:class:`Poses` of the bodies ``need`` (each with its path to the world: see :func:`bodies`).

  ``x_b = x_p + R_p pos_b``, ``R_b = R_p R(quat_b)``; then each joint of b in order: a hinge rotates
  about its anchor by ``q - qpos0``, a slide moves ``x_b`` along its axis.

  Args:
    mx: MJX model (:func:`supported` must hold for the bodies).
    need: body ids, a parent before its children.
    joint_value: ``joint_value(j)`` -> joint j's qpos (a scalar).

  Returns:
    :class:`Poses`.
  """
  parent = np.asarray(mx.body_parentid)
  dt = mx.body_pos.dtype
  bq = quat_mats(mx.body_quat)
  joints = _joint_arrays(mx)
  xpos = {0: jnp.zeros((3,), dt)}
  xmat = {0: jnp.eye(3, dtype=dt)}
  axes, anchors = {}, {}
  for b in need:
    p = int(parent[b])
    start, num = int(mx.body_jntadr[b]), int(mx.body_jntnum[b])
    values = {j: jnp.asarray(joint_value(j)) for j in range(start, start + num)}
    pos = xpos[p] + xmat[p] @ mx.body_pos[b]
    mat = xmat[p] @ bq[b]
    for j in range(start, start + num):
      axis, anchor = mat @ mx.jnt_axis[j], pos + mat @ mx.jnt_pos[j]
      dq = values[j] - mx.qpos0[int(mx.jnt_qposadr[j])]
      if int(mx.jnt_type[j]) == HINGE:
        mat = mat @ _axis_angle(joints, j, dq)
        pos = anchor - mat @ mx.jnt_pos[j]
      else:
        pos = pos + dq * axis
      axes[int(mx.jnt_dofadr[j])], anchors[int(mx.jnt_dofadr[j])] = axis, anchor
    xpos[b], xmat[b] = pos, mat
  return Poses(xpos, xmat, axes, anchors)


class _Dof(NamedTuple):
  """A dof's world axis and anchor (3-tuples) and whether it is a hinge."""
  axis: tuple
  anchor: tuple
  hinge: bool


def _split(mx, poses: Poses):
  """:class:`Poses` as 3-tuples and rows of scalars (see :mod:`ftm_jax.geometry.vec3`)."""
  hinge = lambda d: int(mx.jnt_type[int(mx.dof_jntid[d])]) == HINGE
  dofs = {d: _Dof(vec3.vec(a), vec3.vec(poses.anchor[d]), hinge(d)) for d, a in poses.axis.items()}
  return ({b: vec3.vec(v) for b, v in poses.xpos.items()},
          {b: vec3.rows(v) for b, v in poses.xmat.items()}, dofs)


def _motion(dof: _Dof, point):
  """A dof's ``(w, v)``: angular velocity and the velocity of ``point`` per unit dof speed; None
  for a zero part (w of a slide; v of a hinge at its own anchor, ``point=None``)."""
  if dof.hinge:
    return dof.axis, None if point is None else vec3.cross(dof.axis, vec3.sub(point, dof.anchor))
  return None, dof.axis


def _body_inertia(mx, b: int, xpos, xmat, iquat):
  """Body b's mass, centre of mass and rotational inertia about it in world (6 entries xx, yy,
  zz, xy, xz, yz)."""
  com = vec3.add(xpos[b], vec3.matvec(xmat[b], vec3.vec(mx.body_ipos[b])))
  rot = vec3.matmul(xmat[b], vec3.rows(iquat[b]))
  d = vec3.vec(mx.body_inertia[b])
  e = lambda i, j: rot[i][0] * d[0] * rot[j][0] + rot[i][1] * d[1] * rot[j][1] + (
      rot[i][2] * d[2] * rot[j][2])
  return mx.body_mass[b], com, (e(0, 0), e(1, 1), e(2, 2), e(0, 1), e(0, 2), e(1, 2))


def _composite(members, inertias, o):
  """Mass, first moment ``h = sum m_b r_b`` and rotational inertia ``K = sum I_b + m_b (|r_b|^2 I -
  r_b r_b^T)`` (6 entries) about ``o`` of the bodies ``members`` (``r_b = c_b - o``)."""
  total, h, k = 0.0, (0.0, 0.0, 0.0), (0.0,) * 6
  for b in members:
    m, com, inertia = inertias[b]
    r = vec3.sub(com, o)
    x, y, z = m * r[0], m * r[1], m * r[2]
    total = total + m
    h = vec3.add(h, (x, y, z))
    shift = (y * r[1] + z * r[2], x * r[0] + z * r[2], x * r[0] + y * r[1],
             -x * r[1], -x * r[2], -y * r[2])
    k = tuple(a + i + c for a, i, c in zip(k, inertia, shift))
  return total, h, k


def _sym_matvec(k, w):
  xx, yy, zz, xy, xz, yz = k
  return (xx * w[0] + xy * w[1] + xz * w[2], xy * w[0] + yy * w[1] + yz * w[2],
          xz * w[0] + yz * w[1] + zz * w[2])


def _inertia_term(total, h, k, wi, vi, wj, vj):
  """``M_s vi.vj + vi.(wj x h) + vj.(wi x h) + wi^T K wj``, None standing for a zero vector."""
  out = 0.0
  if vi is not None and vj is not None:
    out = out + total * vec3.dot(vi, vj)
  if wj is not None and vi is not None:
    out = out + vec3.dot(vi, vec3.cross(wj, h))
  if wi is not None and vj is not None:
    out = out + vec3.dot(vj, vec3.cross(wi, h))
  if wi is not None and wj is not None:
    out = out + vec3.dot(wi, _sym_matvec(k, wj))
  return out


def chain_terms(mx, chains, poses: Poses, *, mass: bool = True, gravity: bool = False):
  """Each chain's tip, Jacobian, mass-matrix block and gravity torque (MuJoCo's definitions).

  Args:
    mx: MJX model (:func:`supported` must hold).
    chains: the :class:`~ftm_jax.hand.chain.FingerChain` s.
    poses: :func:`body_poses` of (at least) :func:`bodies` of the chains.
    mass: compute the mass matrices.
    gravity: compute the gravity torques (0 where the model disables gravity).

  Returns:
    One :class:`ChainTerms` per chain, in world coordinates.
  """
  parent = np.asarray(mx.body_parentid)
  xpos, xmat, dofs = _split(mx, poses)
  iquat = quat_mats(mx.body_iquat) if mass or gravity else None
  dt = mx.body_pos.dtype
  full = lambda x: jnp.asarray(x, dt)[None]
  parts, sizes = [], []
  for f in chains:
    tip = vec3.add(xpos[f.tip_body], vec3.matvec(xmat[f.tip_body], f.tip_offset))
    path = set(ancestors(parent, f.tip_body))
    jac = [_motion(dofs[d], tip)[1] if b in path else (0.0,) * 3
           for d, b in zip(f.dof_adr, _dof_bodies(mx, f.dof_adr))]
    mm = grav = None
    if mass or gravity:
      mm, grav = _chain_dynamics(mx, f, xpos, xmat, iquat, dofs, parent, mass, gravity)
    m = len(f.dof_adr)
    rows = list(tip) + [jac[j][i] for i in range(3) for j in range(m)]
    rows += [] if mm is None else [x for r in mm for x in r]
    rows += [] if grav is None else list(grav)
    parts += rows
    sizes.append(len(rows))
  # one concatenate of every output entry (see ftm_jax.geometry.vec3)
  flat = jnp.concatenate([full(x) for x in parts])
  out, at = [], 0
  for f, n in zip(chains, sizes):
    m = len(f.dof_adr)
    rows = flat[at:at + n]
    at += n
    tip, jac, rest = rows[:3], rows[3:3 + 3 * m].reshape(3, m), rows[3 + 3 * m:]
    mm = rest[:m * m].reshape(m, m) if mass else None
    grav = rest[m * m if mass else 0:] if gravity else None
    out.append(ChainTerms(tip, jac, mm, grav))
  return tuple(out)


def _deeper(mx, parent, a: int, b: int):
  """Of dofs a, b, the one whose motion moves the other's subtree (its body is a descendant, or the
  same body and the later joint), or None when neither is an ancestor of the other."""
  ba, bb = _dof_bodies(mx, (a, b))
  if ba == bb:
    return max(a, b)
  if ba in ancestors(parent, bb):
    return b
  if bb in ancestors(parent, ba):
    return a
  return None


def _chain_dynamics(mx, f, xpos, xmat, iquat, dofs, parent, mass: bool, gravity: bool):
  """The chain's mass-matrix block (rows of entries) and gravity torques (entries), or None."""
  dof_list = list(f.dof_adr)
  bodies_of = dict(zip(dof_list, _dof_bodies(mx, dof_list)))
  members = sorted({s for d in dof_list for s in _subtree(parent, bodies_of[d])})
  inertias = {b: _body_inertia(mx, b, xpos, xmat, iquat) for b in members}
  comp = {d: _composite(_subtree(parent, bodies_of[d]), inertias, dofs[d].anchor)
          for d in dof_list}
  mm = None
  if mass:
    entry = {}
    for a, i in enumerate(dof_list):
      for j in dof_list[a:]:
        deep = _deeper(mx, parent, i, j)
        if deep is None:
          entry[i, j] = 0.0
          continue
        other = i if deep == j else j
        wd, vd = _motion(dofs[deep], None)
        wo, vo = _motion(dofs[other], dofs[deep].anchor)
        val = _inertia_term(*comp[deep], wo, vo, wd, vd)
        entry[i, j] = val + mx.dof_armature[i] if i == j else val
    pos = {d: a for a, d in enumerate(dof_list)}
    mm = [[entry[(i, j) if pos[i] <= pos[j] else (j, i)] for j in dof_list] for i in dof_list]
  grav = None
  if gravity:
    on = (int(mx.opt.disableflags) & _GRAVITY_BIT) == 0
    g = vec3.scale(1.0 if on else 0.0, vec3.vec(mx.opt.gravity))
    grav = []
    for d in dof_list:
      total, h, _ = comp[d]
      w, v = _motion(dofs[d], None)
      grav.append(-vec3.dot(g, vec3.scale(total, v) if w is None else vec3.cross(w, h)))
  return mm, grav
