"""Fingertip positions, point Jacobians, mass matrices and gravity torques of the finger chains, from
the MJX model's arrays, for a batch that trails (every array ``(..., *batch)``).

MJX's ``kinematics``, ``com_pos``, ``crb``, ``full_m`` and ``jac`` work on one configuration of the
whole model (vmapped over a batch, each small matrix product is a loop over a leading batch axis)
and return every body, the whole (nv, nv) mass matrix and (nv, 3) point Jacobians. A finger's
metrics need its tip, its Jacobian on its own dofs and the block of M on them. This module computes
exactly those, with the batch as the minor axis of every array (elementwise loops over it):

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

import jax
import jax.numpy as jnp
import numpy as np

_SLIDE, _HINGE = 2, 3  # mjJNT_SLIDE, mjJNT_HINGE
_GRAVITY_BIT = 128  # mjDSBL_GRAVITY


class ChainTerms(NamedTuple):
  """One chain's terms, trailing batch.

  Attributes:
    tip: (3, *batch) fingertip in world (m).
    jac: (3, m, *batch) translational Jacobian on the chain's dofs.
    mass: (m, m, *batch) the block of the mass matrix on them (armature included), or None.
    gravity: (m, *batch) gravity torque ``G(q)`` on them, or None.
  """
  tip: jnp.ndarray
  jac: jnp.ndarray
  mass: jnp.ndarray | None
  gravity: jnp.ndarray | None


def _ancestors(parent, b: int) -> list[int]:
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


def bodies(mx, chains) -> tuple[int, ...]:
  """The bodies whose poses the chains' terms need: the tips' paths and the subtrees of the chains'
  dof bodies, sorted (a parent before its children)."""
  parent = np.asarray(mx.body_parentid)
  need = set()
  for f in chains:
    need.update(_ancestors(parent, f.tip_body))
    for b in _dof_bodies(mx, f.dof_adr):
      for s in _subtree(parent, b):
        need.update(_ancestors(parent, s))
  return tuple(sorted(need))


def supported(mx, chains) -> str | None:
  """Why :func:`chain_terms` does not apply to the chains of an MJX (or MuJoCo) model, or None.

  Args:
    mx: MJX model (or ``mujoco.MjModel``: only its integer structure is read).
    chains: the :class:`~ftm_jax.hand.chain.FingerChain` s.

  Returns:
    None when it applies; else a sentence.
  """
  jtype = np.asarray(mx.jnt_type)
  for b in bodies(mx, chains):
    start, num = int(mx.body_jntadr[b]), int(mx.body_jntnum[b])
    for j in range(start, start + num):
      if int(jtype[j]) not in (_SLIDE, _HINGE):
        return f"body {b} moves by a free or ball joint (joint {j})"
  return None


# Vectors are 3-tuples and matrices 3-tuples of rows of (*batch) arrays or scalars: every operation
# is elementwise over the batch and nothing is stacked but the outputs (XLA:CPU materialises every
# stacked intermediate; in this form the 2^14 chunk of a whole-hand pass costs a fraction of it).


def _vec(x):
  return (x[0], x[1], x[2])


def _add(a, b):
  return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _sub(a, b):
  return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _scale(s, a):
  return (s * a[0], s * a[1], s * a[2])


def _cross(a, b):
  return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a, b):
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _matvec(m, v):
  return (_dot(m[0], v), _dot(m[1], v), _dot(m[2], v))


def _matmul(a, b):
  cols = ((b[0][0], b[1][0], b[2][0]), (b[0][1], b[1][1], b[2][1]), (b[0][2], b[1][2], b[2][2]))
  return tuple((_dot(r, cols[0]), _dot(r, cols[1]), _dot(r, cols[2])) for r in a)


def _quat_mat(q):
  """Rotation matrix of a unit quaternion (w, x, y, z)."""
  w, x, y, z = q[0], q[1], q[2], q[3]
  return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
          (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
          (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def _axis_angle(axis, angle):
  """Rotation matrix about a unit axis by ``angle`` (*batch): the matrix of MuJoCo's
  ``mju_axisAngle2Quat`` (Rodrigues' formula)."""
  c, s = jnp.cos(angle), jnp.sin(angle)
  t = 1 - c
  x, y, z = axis[0], axis[1], axis[2]
  return ((c + t * x * x, t * x * y - s * z, t * x * z + s * y),
          (t * x * y + s * z, c + t * y * y, t * y * z - s * x),
          (t * x * z - s * y, t * y * z + s * x, c + t * z * z))


class _Dof(NamedTuple):
  """A dof's world axis and anchor (3-tuples) and whether it is a hinge."""
  axis: tuple
  anchor: tuple
  hinge: bool


def _poses(mx, need, joint_value):
  """Body poses and dof axes (mj_kinematics) of the bodies ``need``; ``joint_value(j)`` gives joint
  j's qpos (*batch)."""
  parent = np.asarray(mx.body_parentid)
  xpos = {0: (0.0, 0.0, 0.0)}
  xmat = {0: ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))}
  dofs = {}
  for b in need:
    p = int(parent[b])
    pos = _add(xpos[p], _matvec(xmat[p], _vec(mx.body_pos[b])))
    mat = _matmul(xmat[p], _quat_mat(mx.body_quat[b]))
    start, num = int(mx.body_jntadr[b]), int(mx.body_jntnum[b])
    for j in range(start, start + num):
      jpos, jaxis = _vec(mx.jnt_pos[j]), _vec(mx.jnt_axis[j])
      axis = _matvec(mat, jaxis)
      anchor = _add(pos, _matvec(mat, jpos))
      dq = jnp.asarray(joint_value(j)) - mx.qpos0[int(mx.jnt_qposadr[j])]
      hinge = int(mx.jnt_type[j]) == _HINGE
      if hinge:
        mat = _matmul(mat, _axis_angle(jaxis, dq))
        pos = _sub(anchor, _matvec(mat, jpos))
      else:
        pos = _add(pos, _scale(dq, axis))
      dofs[int(mx.jnt_dofadr[j])] = _Dof(axis, anchor, hinge)
    xpos[b], xmat[b] = pos, mat
  xpos, xmat, axes = jax.lax.optimization_barrier(
      (xpos, xmat, {d: (v.axis, v.anchor) for d, v in dofs.items()}))
  return xpos, xmat, {d: _Dof(*axes[d], v.hinge) for d, v in dofs.items()}


def _motion(dof: _Dof, point):
  """A dof's ``(w, v)``: angular velocity and the velocity of ``point`` per unit dof speed; None
  for a zero part (w of a slide; v of a hinge at its own anchor, ``point=None``)."""
  if dof.hinge:
    return dof.axis, None if point is None else _cross(dof.axis, _sub(point, dof.anchor))
  return None, dof.axis


def _body_inertia(mx, b: int, xpos, xmat):
  """Body b's mass, centre of mass and rotational inertia about it in world (6 entries xx, yy,
  zz, xy, xz, yz)."""
  com = _add(xpos[b], _matvec(xmat[b], _vec(mx.body_ipos[b])))
  rot = _matmul(xmat[b], _quat_mat(mx.body_iquat[b]))
  d = _vec(mx.body_inertia[b])
  e = lambda i, j: rot[i][0] * d[0] * rot[j][0] + rot[i][1] * d[1] * rot[j][1] + (
      rot[i][2] * d[2] * rot[j][2])
  return mx.body_mass[b], com, (e(0, 0), e(1, 1), e(2, 2), e(0, 1), e(0, 2), e(1, 2))


def _composite(members, inertias, o):
  """Mass, first moment ``h = sum m_b r_b`` and rotational inertia ``K = sum I_b + m_b (|r_b|^2 I -
  r_b r_b^T)`` (6 entries) about ``o`` of the bodies ``members`` (``r_b = c_b - o``)."""
  total, h, k = 0.0, (0.0, 0.0, 0.0), (0.0,) * 6
  for b in members:
    m, com, inertia = inertias[b]
    r = _sub(com, o)
    x, y, z = m * r[0], m * r[1], m * r[2]
    total = total + m
    h = _add(h, (x, y, z))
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
    out = out + total * _dot(vi, vj)
  if wj is not None and vi is not None:
    out = out + _dot(vi, _cross(wj, h))
  if wi is not None and vj is not None:
    out = out + _dot(vj, _cross(wi, h))
  if wi is not None and wj is not None:
    out = out + _dot(wi, _sym_matvec(k, wj))
  return out


def chain_terms(mx, chains, joint_value, *, mass: bool = True, gravity: bool = False):
  """Each chain's tip, Jacobian, mass-matrix block and gravity torque (MuJoCo's definitions).

  Args:
    mx: MJX model (:func:`supported` must hold).
    chains: the :class:`~ftm_jax.hand.chain.FingerChain` s.
    joint_value: ``joint_value(j)`` -> joint j's qpos (*batch) (the same batch for every joint, or
      scalars); called for every joint on the needed bodies.
    mass: compute the mass matrices.
    gravity: compute the gravity torques (0 where the model disables gravity).

  Returns:
    One :class:`ChainTerms` per chain, in world coordinates.
  """
  need = bodies(mx, chains)
  parent = np.asarray(mx.body_parentid)
  xpos, xmat, dofs = _poses(mx, need, joint_value)
  dt = mx.body_pos.dtype
  shape = jnp.broadcast_shapes(*[jnp.shape(jnp.asarray(joint_value(j))) for j in
                                 range(int(mx.njnt)) if int(mx.jnt_bodyid[j]) in need])
  full = lambda x: jnp.broadcast_to(jnp.asarray(x, dt), shape)[None]
  parts, sizes = [], []
  for f in chains:
    tip = _add(xpos[f.tip_body], _matvec(xmat[f.tip_body], f.tip_offset))
    path = set(_ancestors(parent, f.tip_body))
    jac = [_motion(dofs[d], tip)[1] if b in path else (0.0,) * 3
           for d, b in zip(f.dof_adr, _dof_bodies(mx, f.dof_adr))]
    mm = grav = None
    if mass or gravity:
      mm, grav = _chain_dynamics(mx, f, xpos, xmat, dofs, parent, mass, gravity)
    m = len(f.dof_adr)
    rows = list(tip) + [jac[j][i] for i in range(3) for j in range(m)]
    rows += [] if mm is None else [x for r in mm for x in r]
    rows += [] if grav is None else list(grav)
    parts += rows
    sizes.append(len(rows))
  # one concatenate of every output row: nested stacks of these expressions compile to loops that
  # XLA:CPU runs tens of times slower
  flat = jnp.concatenate([full(x) for x in parts])
  out, at = [], 0
  for f, n in zip(chains, sizes):
    m = len(f.dof_adr)
    rows = flat[at:at + n]
    at += n
    tip, jac, rest = rows[:3], rows[3:3 + 3 * m].reshape((3, m) + shape), rows[3 + 3 * m:]
    mm = rest[:m * m].reshape((m, m) + shape) if mass else None
    grav = rest[m * m if mass else 0:] if gravity else None
    out.append(ChainTerms(tip, jac, mm, grav))
  return tuple(out)


def _deeper(mx, parent, a: int, b: int):
  """Of dofs a, b, the one whose motion moves the other's subtree (its body is a descendant, or the
  same body and the later joint), or None when neither is an ancestor of the other."""
  ba, bb = _dof_bodies(mx, (a, b))
  if ba == bb:
    return max(a, b)
  if ba in _ancestors(parent, bb):
    return b
  if bb in _ancestors(parent, ba):
    return a
  return None


def _chain_dynamics(mx, f, xpos, xmat, dofs, parent, mass: bool, gravity: bool):
  """The chain's mass-matrix block (rows of entries) and gravity torques (entries), or None."""
  dof_list = list(f.dof_adr)
  bodies_of = dict(zip(dof_list, _dof_bodies(mx, dof_list)))
  members = sorted({s for d in dof_list for s in _subtree(parent, bodies_of[d])})
  inertias = {b: _body_inertia(mx, b, xpos, xmat) for b in members}
  inertias = jax.lax.optimization_barrier(inertias)
  comp = {d: _composite(_subtree(parent, bodies_of[d]), inertias, dofs[d].anchor)
          for d in dof_list}
  comp = jax.lax.optimization_barrier(comp)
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
    g = _scale(1.0 if on else 0.0, _vec(mx.opt.gravity))
    grav = []
    for d in dof_list:
      total, h, _ = comp[d]
      w, v = _motion(dofs[d], None)
      grav.append(-_dot(g, _scale(total, v) if w is None else _cross(w, h)))
  return mm, grav
