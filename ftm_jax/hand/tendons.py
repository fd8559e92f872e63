"""Tendon lengths, moment arms on chosen dofs and spring torques, for the tendons a map needs.

``mjx.tendon`` computes every tendon's length and its full (ntendon, nv) Jacobian ``ten_J``, each
path segment's moment from two (nv, 3) point Jacobians whose body masks it rebuilds by a tree scan
per point; ``mjx.kinematics`` places every geom and site of the hand. A finger's metrics need only
the rows of its inputs and springs (:attr:`~ftm_jax.hand.chain.FingerChain.springs`), on its own
dofs. :func:`tendon_state` computes exactly those from body poses (:class:`Frames`: MJX's, or the
chains' own from :mod:`ftm_jax.hand.rigid`):

* each sphere or cylinder wrap in its geom's frame (:func:`ftm_jax.hand.wrapping.wrap_local`),
  where a site on the geom's own body has constant coordinates; lengths (frame-independent) there;
* the moment of a segment between two bodies from its ends' 6-vectors against the motion axes,

  ``ten_J[t, i] = sum_(segments s of t) (e_i(p1_s) - e_i(p0_s)) . u_s / divisor_s``,
  ``e_i(p) . u = cdof_i . [(p - c) x u, u]`` for dof i an ancestor of the point's body (else 0),

  with ``u_s`` the unit vector along the segment, ``c`` a reference point of the point's tree (MJX:
  its subtree centre of mass; any point gives the same value, ``cdof_i`` being the velocity of
  the motion at ``c``) and ``divisor_s`` the pulley divisor: MuJoCo's ``mj_tendon``, term by term (a segment with
  both ends on one body has no moment), summed by static 0/1 matrices.

Fixed tendons: ``L = sum_j coef_j q_j``, ``ten_J`` the coefficients. Springs at zero velocity
(``mj_passive`` without dampers): tendon ``f = k (L_lo - L)`` below the spring's lower length,
``k (L_hi - L)`` above its upper one, 0 in between (two-sided when ``L_lo = L_hi``), torque
``ten_J^T f``; joint ``-k (q - q_spring)``.

:func:`supported` says when this applies: spatial tendons of sites, pulleys and single sphere or
cylinder wraps (no consecutive wrapping geoms, no spools, no inside wrapping, no cables), no
gravity compensation, no fluid forces, hinge and slide dofs. Otherwise the caller uses
``mjx.tendon`` and ``mjx.passive``. Results equal MuJoCo's C API (``tests/hand/test_tendons.py``).

References:
  MuJoCo documentation, "Tendons" and "Passive forces"; ``mujoco.mjx._src.smooth.tendon``,
  ``mujoco.mjx._src.passive``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from ftm_jax.hand import wrapping

_JOINT, _PULLEY, _SITE, _SPHERE, _CYLINDER = 1, 2, 3, 4, 5
HINGE = 3  # mjJNT_HINGE
_HINGE_SLIDE = (2, HINGE)  # mjJNT_SLIDE, mjJNT_HINGE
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


class Frames(NamedTuple):
  """The body poses and dof motions a :func:`tendon_state` is computed from (MJX data after
  ``mjx.kinematics`` and ``com_pos``: :func:`frames_from_data`; or the hand's own rigid-body poses).
  Rows of bodies and dofs the tendons do not involve are not read.

  Attributes:
    xpos: (nbody, 3) body positions in world (m).
    xmat: (nbody, 3, 3) body orientations.
    ref: (nbody, 3) each body's reference point, one per kinematic tree (MJX: the tree's
      ``subtree_com``).
    cdof: (nv, 6) each dof's motion ``[w, v]`` per unit speed: angular velocity w and the velocity v
      of its tree's reference point (MJX's ``cdof``).
  """
  xpos: jnp.ndarray
  xmat: jnp.ndarray
  ref: jnp.ndarray
  cdof: jnp.ndarray


def frames_from_data(mx, d) -> Frames:
  """:class:`Frames` of MJX data after ``mjx.kinematics`` and ``mjx.com_pos``."""
  return Frames(d.xpos, d.xmat, d.subtree_com[np.asarray(mx.body_rootid)], d.cdof)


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
  them. ``mx``: an MJX model or a ``mujoco.MjModel`` (only their integer structure is read)."""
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
  fixed: list            # (row, qpos adr, dof adr, coef) of the fixed tendons' joints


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


def bodies(mx, tendons) -> tuple[int, ...]:
  """The bodies whose poses :func:`tendon_state` of ``tendons`` reads: those of their sites and
  wrapping geoms, sorted."""
  paths = _paths(mx, tuple(int(t) for t in tendons))
  site_body, geom_body = np.asarray(mx.site_bodyid), np.asarray(mx.geom_bodyid)
  w = paths.wraps
  sites = np.concatenate([paths.pairs.ravel(), w[:, 0], w[:, 2], w[:, 3][w[:, 3] >= 0]])
  return tuple(sorted({int(b) for b in site_body[sites]} | {int(b) for b in geom_body[w[:, 1]]}))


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


def _rows(n: int, parts):
  """The (n, ...) array whose rows ``idx`` are ``values`` for each ``(idx, values)`` of ``parts``
  (static indices; rows stacked, no scatter)."""
  if len(parts) == 1 and np.array_equal(parts[0][0], np.arange(n)):
    return parts[0][1]
  where = {}
  for idx, values in parts:
    for k, i in enumerate(np.asarray(idx, int)):
      where[int(i)] = (values, k)
  return jnp.stack([where[i][0][where[i][1]] for i in range(n)])


def tendon_state(mx, frames: Frames, qpos, tendons, dofs) -> TendonState:
  """Lengths and moment arms ``ten_J[tendons][:, dofs]`` at one configuration (see the module
  docstring; :func:`supported` must hold).

  Each wrap is solved in its geom's frame, where a site on the geom's own body has constant
  coordinates; lengths are frame-independent, and only segments between two bodies (which alone
  have a moment) are placed in the world.

  Args:
    mx: MJX model.
    frames: :class:`Frames` of the configuration (at least of the :func:`bodies` of ``tendons``
      and of ``dofs``).
    qpos: (nq,) the configuration (fixed tendons read it).
    tendons: the tendon ids (static), in the order of the result's rows.
    dofs: the dof ids (static), in the order of its columns.

  Returns:
    :class:`TendonState`.
  """
  tendons = tuple(int(t) for t in tendons)
  dofs = np.asarray(dofs, int)
  dtype = frames.xpos.dtype
  paths = _paths(mx, tendons)
  site_body, geom_body = np.asarray(mx.site_bodyid), np.asarray(mx.geom_bodyid)
  n_rows = len(tendons)

  def world(ids):  # sites in the world frame
    b = site_body[ids]
    return frames.xpos[b] + _rotate(frames.xmat[b], mx.site_pos[ids])

  lengths = []  # (rows, values) to add
  ends = []     # moment segments: (p0, body0, p1, body1, rows, divisors, active)
  if len(paths.pairs):
    a, b = paths.pairs[:, 0], paths.pairs[:, 1]
    pa, pb = world(a), world(b)
    lengths.append((paths.pair_row, jnp.linalg.norm(pb - pa, axis=-1) / paths.pair_div))
    mv = site_body[a] != site_body[b]
    if mv.any():
      ends.append((pa[mv], site_body[a][mv], pb[mv], site_body[b][mv], paths.pair_row[mv],
                   paths.pair_div[mv], jnp.ones((int(mv.sum()),), bool)))
  if len(paths.wraps):
    w = paths.wraps
    n = len(w)
    g, gb = w[:, 1], geom_body[w[:, 1]]
    qg = _quat_mat(mx.geom_quat[g])  # the geoms' orientations in their bodies' frames

    def local(ids, k):  # sites ids[k] in the frames of wraps k's geoms
      same = site_body[ids[k]] == gb[k]
      parts = []
      if same.any():  # constant: Q_g^T (site_pos - geom_pos)
        j = k[same]
        parts.append((np.flatnonzero(same), mx.site_pos[ids[j]] - mx.geom_pos[g[j]]))
      if not same.all():  # Q_g^T (R_gb^T (x_site - x_gb) - geom_pos)
        j = k[~same]
        rel = world(ids[j]) - frames.xpos[gb[j]]
        parts.append((np.flatnonzero(~same), jnp.einsum("kji,kj->ki", frames.xmat[gb[j]], rel)
                      - mx.geom_pos[g[j]]))
      return jnp.einsum("kji,kj->ki", qg[k], _rows(len(k), parts))
    has_side = w[:, 3] >= 0
    side_ids = np.where(has_side, w[:, 3], w[:, 0])  # no side site: any point (not used)
    # wraps whose sites all sit on the geom's body are the same at every configuration: solved
    # apart, so that they stay outside the batch
    on_one_body = ((site_body[w[:, 0]] == gb) & (site_body[w[:, 2]] == gb)
                   & (site_body[side_ids] == gb))
    size = mx.geom_size[g, 0]
    parts, p0s, p1s = [], [], []
    for sphere in (False, True):
      for const in (True, False):
        k = np.flatnonzero((paths.wrap_sphere == sphere) & (on_one_body == const))
        if k.size:
          p0, p1 = local(w[:, 0], k), local(w[:, 2], k)
          parts.append((k, wrapping.wrap_local(p0, p1, local(side_ids, k), size[k],
                                               jnp.asarray(has_side[k]), sphere)))
          p0s.append((k, p0))
          p1s.append((k, p1))
    wl, t0, t1 = (_rows(n, [(k, r[i]) for k, r in parts]) for i in range(3))
    p0, p1 = _rows(n, p0s), _rows(n, p1s)
    wrapped = wl >= 0
    norm = lambda v: jnp.linalg.norm(v, axis=-1)
    seg = jnp.where(wrapped, norm(t0 - p0) + wl + norm(p1 - t1), norm(p1 - p0))
    lengths.append((paths.wrap_row, seg / paths.wrap_div))
    # segments between bodies, in the world: s0 -> s1 unwrapped, s0 -> t0 and t1 -> s1 wrapped
    b0, b1 = site_body[w[:, 0]], site_body[w[:, 2]]
    on_geom = lambda t, k: frames.xpos[gb[k]] + _rotate(frames.xmat[gb[k]], mx.geom_pos[g[k]]
                                                  + jnp.einsum("kij,kj->ki", qg[k], t[k]))
    for mv, p, bp, q, bq, active in (
        (b0 != b1, lambda k: world(w[k, 0]), b0, lambda k: world(w[k, 2]), b1, ~wrapped),
        (b0 != gb, lambda k: world(w[k, 0]), b0, lambda k: on_geom(t0, k), gb, wrapped),
        (gb != b1, lambda k: on_geom(t1, k), gb, lambda k: world(w[k, 2]), b1, wrapped)):
      k = np.flatnonzero(mv)
      if k.size:
        ends.append((p(k), bp[k], q(k), bq[k], paths.wrap_row[k], paths.wrap_div[k], active[k]))
  length = jnp.zeros((n_rows,), dtype)
  for rows_, values in lengths:
    scatter = np.zeros((n_rows, len(rows_)))
    scatter[rows_, np.arange(len(rows_))] = 1.0
    length = length + jnp.asarray(scatter, dtype) @ values.astype(dtype)
  moment = jnp.zeros((n_rows, len(dofs)), dtype)
  if ends:
    cat = lambda i: (jnp.concatenate([e[i] for e in ends]) if i in (0, 2, 6)
                     else np.concatenate([e[i] for e in ends]))
    a, ba, b, bb, row, div, on = (cat(i) for i in range(7))
    dif = b - a
    seg_len = jnp.linalg.norm(dif, axis=-1)
    small = seg_len < _MINVAL
    unit = jnp.where(small[:, None], jnp.asarray([1.0, 0.0, 0.0], dtype),
                     dif / jnp.where(small, 1.0, seg_len)[:, None])
    moment = _moments(mx, frames, dofs, n_rows, row, div, on, unit, ((b, bb, 1.0), (a, ba, -1.0)))
  for row_, qadr, dadr, coef in paths.fixed:
    length = length.at[row_].add(coef * qpos[qadr])
    col = np.flatnonzero(dofs == dadr)
    if col.size:
      moment = moment.at[row_, int(col[0])].set(coef)
  return TendonState(length, moment)


def _moments(mx, frames, dofs, n_rows, row, div, on, unit, ends):
  """``ten_J[:, dofs]`` of straight segments between two bodies: each end contributes
  ``+-[(p - c) x u, u] / div`` (its 6-vector) where ``on``; the moment of dof i on tendon r is
  ``cdof_i`` against the sum of row r's 6-vectors on the bodies dof i moves (its body's subtree).

  Static 0/1 matrices do the sums: ends -> (body, row) cells -> (row, dof) pairs that have any."""
  dtype = unit.dtype
  com = frames.ref
  scale = jnp.where(on, 1.0, 0.0).astype(dtype) / jnp.asarray(div, dtype)
  e = jnp.concatenate([jnp.concatenate([jnp.cross(p - com[body], unit), unit], axis=-1)
                       * (sign * scale)[:, None] for p, body, sign in ends])  # (K, 6)
  body = np.concatenate([b for _, b, _ in ends])
  rows = np.concatenate([row for _ in ends])
  cells = sorted({(int(b), int(r)) for b, r in zip(body, rows)})
  cell = {c: j for j, c in enumerate(cells)}
  to_cell = np.zeros((len(cells), len(body)))
  to_cell[[cell[(int(b), int(r))] for b, r in zip(body, rows)], np.arange(len(body))] = 1.0
  moves = np.stack([_ancestor_dofs(mx, b, dofs) for b, _ in cells])  # (C, D)
  pairs = [(r, i) for r in range(n_rows) for i in range(len(dofs))
           if any(moves[j, i] and cells[j][1] == r for j in range(len(cells)))]
  if not pairs:
    return jnp.zeros((n_rows, len(dofs)), dtype)
  to_pair = np.zeros((len(pairs), len(cells)))
  for p, (r, i) in enumerate(pairs):
    for j, (_, rc) in enumerate(cells):
      to_pair[p, j] = float(rc == r and moves[j, i])
  v = jnp.asarray(to_pair @ to_cell, dtype) @ e  # (P, 6): each pair's summed 6-vector
  vals = jnp.sum(v * frames.cdof[dofs[[i for _, i in pairs]]], axis=-1)
  place = np.zeros((n_rows * len(dofs), len(pairs)))
  place[[r * len(dofs) + i for r, i in pairs], np.arange(len(pairs))] = 1.0
  return (jnp.asarray(place, dtype) @ vals).reshape(n_rows, len(dofs))


def spring_torque(mx, qpos, state: TendonState, tendons, dofs):
  """The passive torque on ``dofs`` at zero velocity: the tendon springs of ``tendons`` (for
  ``qfrc_passive``, every tendon with a spring and a moment on the dofs must be among them; see
  :func:`touching`) and the joint springs.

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
