"""Tendon lengths, moment arms on chosen dofs and spring torques, for the tendons a map needs.

``mjx.tendon`` computes every tendon's length and its full (ntendon, nv) Jacobian ``ten_J``, each
path segment's moment from two (nv, 3) point Jacobians whose body masks it rebuilds by a tree scan
per point; ``mjx.kinematics`` places every geom and site of the hand. A finger's metrics need only
the rows of its inputs and springs, on its own dofs. :func:`tendon_state` computes exactly those,
with the same MJX geometry (``local_to_global`` for the sites and wrapping geoms on the paths,
MJX's ``wrap`` for sphere and cylinder wrapping), and the moment of a segment from its endpoints'
6-vectors against the motion axes:

  ``ten_J[t, i] = sum_(segments s of t) (e_i(p1_s) - e_i(p0_s)) . u_s / divisor_s``,
  ``e_i(p) . u = cdof_i . [(p - c) x u, u]`` for dof i an ancestor of the point's body (else 0),

with ``u_s`` the unit vector along the segment, ``c`` the subtree centre of mass of the point's
tree and ``divisor_s`` the pulley divisor: MuJoCo's ``mj_tendon`` and ``mjx.tendon``, term by term
(segments on one body contribute no moment). Fixed tendons: ``L = sum_j coef_j q_j``, ``ten_J`` the
coefficients. Springs at zero velocity (``mj_passive`` without dampers): tendon
``f = k (L_lo - L)`` below the spring's lower length, ``k (L_hi - L)`` above its upper one, 0 in
between (two-sided when ``L_lo = L_hi``), torque ``ten_J^T f``; joint ``-k (q - q_spring)``.

:func:`supported` says when this applies: spatial tendons of sites, pulleys and single sphere or
cylinder wraps (no consecutive wrapping geoms, no spools, no cables), no gravity compensation, no
fluid forces, hinge and slide dofs. Otherwise the caller uses ``mjx.tendon`` and ``mjx.passive``.
Results equal MuJoCo's C API (``tests/hand/test_tendons.py``).

References:
  MuJoCo documentation, "Tendons" and "Passive forces"; ``mujoco.mjx._src.smooth.tendon``,
  ``mujoco.mjx._src.passive``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ftm_jax.hand import wrapping

_JOINT, _PULLEY, _SITE, _SPHERE, _CYLINDER = 1, 2, 3, 4, 5
_HINGE_SLIDE = (2, 3)  # mjJNT_SLIDE, mjJNT_HINGE
_SPRING_BIT = 32  # mjDSBL_SPRING
_MINVAL = 1e-15  # mjMINVAL


class TendonState(NamedTuple):
  """Lengths and moment arms of the chosen tendons on the chosen dofs.

  Attributes:
    length: (T,) tendon lengths ``ten_length`` (m).
    moment: (T, D) ``ten_J`` restricted to the dofs (m per rad for a hinge).
  """
  length: jnp.ndarray
  moment: jnp.ndarray


def supported(mx, dofs) -> str | None:
  """Why :func:`tendon_state` and :func:`spring_torque` do not apply to an MJX model, or None.

  Args:
    mx: MJX model.
    dofs: the dofs the moments are wanted on.

  Returns:
    None when they apply; else a sentence (the caller then uses ``mjx.tendon``/``mjx.passive``).
  """
  types = np.asarray(mx.wrap_type)
  if np.any((types != _JOINT) & (types != _PULLEY) & (types != _SITE) & (types != _SPHERE)
            & (types != _CYLINDER)):
    return "a tendon winds on a spool"
  geom = (types == _SPHERE) | (types == _CYLINDER)
  if np.any(geom[:-1] & geom[1:]):
    return "a tendon wraps consecutive geoms"
  if np.any(np.asarray(mx._impl.is_wrap_inside)):
    return "a tendon wraps inside a geom (its side site is inside it)"
  if np.any(np.asarray(mx._impl.tendon_iscable)):
    return "a tendon is a cable"
  if mx.flg_gravcomp or mx.opt._impl.has_fluid_params:
    return "the model has gravity compensation or fluid forces"
  jtype = np.asarray(mx.jnt_type)[np.asarray(mx.dof_jntid)[np.asarray(dofs, int)]]
  if not np.all(np.isin(jtype, _HINGE_SLIDE)):
    return "a dof is not a hinge or slide"
  return None


def _ancestor_dofs(mx, body: int, dofs: np.ndarray) -> np.ndarray:
  """(D,) bool: which of ``dofs`` move ``body`` (their body is ``body`` or one of its ancestors)."""
  chain, b = set(), int(body)
  parent = np.asarray(mx.body_parentid)
  while b > 0:
    chain.add(b)
    b = int(parent[b])
  return np.isin(np.asarray(mx.dof_bodyid)[dofs], list(chain))


def touching(mx, dofs) -> tuple[int, ...]:
  """The tendons whose path can move with ``dofs``: a fixed tendon over one of their joints, or a
  spatial tendon with a site or wrapping geom on a body they move. The others have no moment on
  them."""
  dofs = np.asarray(dofs, int)
  out = []
  for t in range(mx.ntendon):
    adr, num = int(mx.tendon_adr[t]), int(mx.tendon_num[t])
    hit = False
    for w in range(adr, adr + num):
      typ, obj = int(mx.wrap_type[w]), int(mx.wrap_objid[w])
      if typ == _JOINT:
        hit |= int(mx.jnt_dofadr[obj]) in set(dofs.tolist())
      elif typ == _SITE:
        hit |= bool(_ancestor_dofs(mx, int(mx.site_bodyid[obj]), dofs).any())
      elif typ in (_SPHERE, _CYLINDER):
        hit |= bool(_ancestor_dofs(mx, int(mx.geom_bodyid[obj]), dofs).any())
    if hit:
      out.append(t)
  return tuple(out)


class _Paths(NamedTuple):
  """Static description of the chosen tendons' path segments (numpy, built at trace time)."""
  pairs: np.ndarray      # (P, 2) site ids of straight site-site segments
  pair_row: np.ndarray   # (P,) row (chosen-tendon index) of each
  pair_div: np.ndarray   # (P,) pulley divisor
  wraps: np.ndarray      # (W, 4) site0, geom, site1, side site (-1: none)
  wrap_row: np.ndarray
  wrap_div: np.ndarray
  wrap_sphere: np.ndarray  # (W,) bool
  fixed: list            # (row, qpos adr, dof adr or -1, coef) of fixed tendons' joints


def _paths(mx, tendons) -> _Paths:
  types, objs, prm = np.asarray(mx.wrap_type), np.asarray(mx.wrap_objid), np.asarray(mx.wrap_prm)
  pairs, pair_row, pair_div = [], [], []
  wraps, wrap_row, wrap_div, sphere = [], [], [], []
  fixed = []
  for row, t in enumerate(tendons):
    adr, num = int(mx.tendon_adr[t]), int(mx.tendon_num[t])
    div = 1.0
    for w in range(adr, adr + num):
      typ = int(types[w])
      if typ == _JOINT:
        fixed.append((row, int(mx.jnt_qposadr[objs[w]]), int(mx.jnt_dofadr[objs[w]]),
                      float(prm[w])))
      elif typ == _PULLEY:
        div = max(_MINVAL, float(prm[w]))
      elif typ == _SITE and w + 1 < adr + num and int(types[w + 1]) == _SITE:
        pairs.append((objs[w], objs[w + 1]))
        pair_row.append(row)
        pair_div.append(div)
      elif typ in (_SPHERE, _CYLINDER):
        wraps.append((objs[w - 1], objs[w], objs[w + 1], int(round(float(prm[w])))))
        wrap_row.append(row)
        wrap_div.append(div)
        sphere.append(typ == _SPHERE)
  i = lambda x, n: np.asarray(x, int).reshape(-1, n)
  return _Paths(i(pairs, 2), np.asarray(pair_row, int), np.asarray(pair_div), i(wraps, 4),
                np.asarray(wrap_row, int), np.asarray(wrap_div), np.asarray(sphere, bool), fixed)


def _rotate(mat, v):
  """(K, 3): ``mat[k] @ v[k]`` for (K, 3, 3) and (K, 3)."""
  return jnp.einsum("kij,kj->ki", mat, v)


def _quat_mat(q):
  """(..., 3, 3) rotation matrices of unit quaternions (..., 4) ``(w, x, y, z)``."""
  w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
  rows = [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
          [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
          [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]
  return jnp.stack([jnp.stack(r, -1) for r in rows], -2)


def tendon_state(mx, d, tendons, dofs) -> TendonState:
  """Lengths and moment arms ``ten_J[tendons][:, dofs]`` of MJX data after ``mjx.kinematics`` and
  ``mjx.com_pos`` (see the module docstring; :func:`supported` must hold).

  Args:
    mx: MJX model.
    d: MJX data with body poses, ``subtree_com`` and ``cdof``.
    tendons: the tendon ids (static), in the order of the result's rows.
    dofs: the dof ids (static), in the order of its columns.

  Returns:
    :class:`TendonState`.
  """
  tendons = tuple(int(t) for t in tendons)
  dofs = np.asarray(dofs, int)
  dtype = d.xpos.dtype
  paths = _paths(mx, tendons)
  site_body, geom_body = np.asarray(mx.site_bodyid), np.asarray(mx.geom_bodyid)
  n_rows = len(tendons)

  def site_pos(ids):
    b = site_body[ids]
    return d.xpos[b] + _rotate(d.xmat[b], mx.site_pos[ids])

  # segments (p0 on body0 -> p1 on body1), active where `on`, divided by their pulley divisor
  p0, p1, b0, b1, seg_row, seg_div, seg_on = [], [], [], [], [], [], []
  if len(paths.pairs):
    p0.append(site_pos(paths.pairs[:, 0]))
    p1.append(site_pos(paths.pairs[:, 1]))
    b0.append(site_body[paths.pairs[:, 0]])
    b1.append(site_body[paths.pairs[:, 1]])
    seg_row.append(paths.pair_row)
    seg_div.append(paths.pair_div)
    seg_on.append(jnp.ones((len(paths.pairs),), bool))
  length = jnp.zeros((n_rows,), dtype)
  if len(paths.wraps):
    w = paths.wraps
    s0, s1, side = site_pos(w[:, 0]), site_pos(w[:, 2]), site_pos(np.maximum(w[:, 3], 0))
    gb = geom_body[w[:, 1]]
    gpos = d.xpos[gb] + _rotate(d.xmat[gb], mx.geom_pos[w[:, 1]])
    gmat = jnp.einsum("kij,kjl->kil", d.xmat[gb], _quat_mat(mx.geom_quat[w[:, 1]]))
    size = mx.geom_size[w[:, 1], 0]
    parts, order = [], []
    for sphere in (False, True):
      sel = np.flatnonzero(paths.wrap_sphere == sphere)
      if sel.size:
        parts.append(wrapping.wrap(s0[sel], s1[sel], gpos[sel], gmat[sel], size[sel], side[sel],
                                   jnp.asarray(w[sel, 3] >= 0), sphere))
        order.append(sel)
    back = np.argsort(np.concatenate(order))
    wl, t0, t1 = (jnp.concatenate([x[i] for x in parts])[back] if len(parts) > 1 else parts[0][i]
                  for i in range(3))
    wrapped = wl >= 0
    # not wrapped: site0 -> site1; wrapped: site0 -> t0, the arc on the geom (no moment), t1 -> site1
    p0 += [s0, s0, t1]
    p1 += [s1, t0, s1]
    b0 += [site_body[w[:, 0]], site_body[w[:, 0]], gb]
    b1 += [site_body[w[:, 2]], gb, site_body[w[:, 2]]]
    seg_row += [paths.wrap_row] * 3
    seg_div += [paths.wrap_div] * 3
    seg_on += [~wrapped, wrapped, wrapped]
    arcs = np.zeros((n_rows, len(w)))
    arcs[paths.wrap_row, np.arange(len(w))] = 1.0 / paths.wrap_div
    length = length + jnp.asarray(arcs, dtype) @ jnp.where(wrapped, wl, 0.0)
  moment = jnp.zeros((n_rows, len(dofs)), dtype)
  if p0:
    p0, p1 = jnp.concatenate(p0), jnp.concatenate(p1)
    b0, b1 = np.concatenate(b0), np.concatenate(b1)
    row, div = np.concatenate(seg_row), np.concatenate(seg_div)
    on = jnp.concatenate(seg_on)
    dif = p1 - p0
    seg_len = jnp.linalg.norm(dif, axis=-1)
    small = seg_len < _MINVAL
    unit = jnp.where(small[:, None], jnp.asarray([1.0, 0.0, 0.0], dtype),
                     dif / jnp.where(small, 1.0, seg_len)[:, None])
    rows = np.zeros((n_rows, len(row)))
    rows[row, np.arange(len(row))] = 1.0 / div
    length = length + jnp.asarray(rows, dtype) @ jnp.where(on, seg_len, 0.0)
    moment = _moments(mx, d, dofs, n_rows, row, div, on, unit, ((p1, b1, 1.0), (p0, b0, -1.0)),
                      b0 != b1)
  for row_, qadr, dadr, coef in paths.fixed:
    length = length.at[row_].add(coef * d.qpos[qadr])
    col = np.flatnonzero(dofs == dadr)
    if col.size:
      moment = moment.at[row_, int(col[0])].set(coef)
  return TendonState(length, moment)


def _moments(mx, d, dofs, n_rows, row, div, on, unit, ends, moving):
  """``ten_J[:, dofs]`` of straight segments: each end contributes ``+-[(p - c) x u, u] / div``
  (the end's 6-vector) to its body; a dof's moment is its motion axis ``cdof`` against the sum over
  the subtree of its body (the bodies it moves). Segments with both ends on one body (``~moving``)
  contribute nothing."""
  dtype = unit.dtype
  com = d.subtree_com[np.asarray(mx.body_rootid)]
  scale = jnp.where(on, 1.0, 0.0).astype(dtype) / jnp.asarray(div, dtype)
  per_body = {}
  for p, body, sign in ends:
    e = jnp.concatenate([jnp.cross(p - com[body], unit), unit], axis=-1) * (sign * scale)[:, None]
    for b in np.unique(body[moving]):
      idx = np.flatnonzero(moving & (body == b))
      gather = np.zeros((n_rows, idx.size))
      gather[row[idx], np.arange(idx.size)] = 1.0
      term = jnp.asarray(gather, dtype) @ e[idx]  # (T, 6)
      per_body[int(b)] = per_body[int(b)] + term if int(b) in per_body else term
  parent = np.asarray(mx.body_parentid)
  nodes = set()
  for b in per_body:
    while b > 0 and b not in nodes:
      nodes.add(b)
      b = int(parent[b])
  subtree = {b: per_body.get(b, jnp.zeros((n_rows, 6), dtype)) for b in nodes}
  for b in sorted(nodes, reverse=True):  # a child's id is larger than its parent's
    if int(parent[b]) in subtree:
      subtree[int(parent[b])] = subtree[int(parent[b])] + subtree[b]
  dof_body = np.asarray(mx.dof_bodyid)[dofs]
  cdof = d.cdof[dofs]
  cols = [jnp.sum(subtree[int(b)] * cdof[i], axis=-1) if int(b) in subtree
          else jnp.zeros((n_rows,), dtype) for i, b in enumerate(dof_body)]
  return jnp.stack(cols, axis=1)


def spring_torque(mx, qpos, state: TendonState, tendons, dofs):
  """The passive torque on ``dofs`` at zero velocity: tendon springs of ``tendons`` (every tendon
  with a moment on the dofs must be among them, see :func:`touching`) and joint springs.

  Args:
    mx: MJX model.
    qpos: (nq,) configuration.
    state: :func:`tendon_state` of ``tendons`` on ``dofs``.
    tendons: the tendon ids of ``state``'s rows.
    dofs: the dof ids of its columns (hinges or slides).

  Returns:
    (D,) ``qfrc_passive[dofs]`` at zero velocity (N m for a hinge).
  """
  dofs = np.asarray(dofs, int)
  dtype = state.moment.dtype
  if mx.opt.disableflags & _SPRING_BIT:
    return jnp.zeros((len(dofs),), dtype)
  t = np.asarray(tendons, int)
  lo, hi = mx.tendon_lengthspring[t, 0], mx.tendon_lengthspring[t, 1]
  k = mx.tendon_stiffness[t]
  below, above = lo - state.length, hi - state.length
  f = jnp.where(below > 0, k * below, 0.0)
  f = jnp.where(above < 0, k * above, f)
  jnt = np.asarray(mx.dof_jntid)[dofs]
  qadr = np.asarray(mx.jnt_qposadr)[jnt]
  joint = -mx.jnt_stiffness[jnt] * (qpos[qadr] - mx.qpos_spring[qadr])
  return state.moment.T @ f.astype(dtype) + joint.astype(dtype)
