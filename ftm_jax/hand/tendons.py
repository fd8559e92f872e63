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
  both ends on one body has no moment), summed per (body, tendon) and then per dof, on 3-tuples
  of scalars (:mod:`ftm_jax.geometry.vec3`).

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

from ftm_jax.geometry import vec3
from ftm_jax.hand import rigid, wrapping

_JOINT, _PULLEY, _SITE, _SPHERE, _CYLINDER = 1, 2, 3, 4, 5
_HINGE_SLIDE = (rigid.SLIDE, rigid.HINGE)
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
  """The body poses and dof motions a :func:`tendon_state` is computed from, per body and per dof
  (MJX data after ``mjx.kinematics`` and ``com_pos``: :func:`frames_from_data`; or the hand's own
  rigid-body poses). Only the bodies and dofs the tendons involve need entries.

  Attributes:
    xpos: body id -> (3,) position in world (m).
    xmat: body id -> (3, 3) orientation.
    ref: body id -> (3,) the reference point of the body's kinematic tree (one per tree; MJX: the
      tree's ``subtree_com``).
    cdof: dof id -> (6,) the dof's motion ``[w, v]`` per unit speed: angular velocity w and the
      velocity v of its tree's reference point (MJX's ``cdof``).
  """
  xpos: dict
  xmat: dict
  ref: dict
  cdof: dict


def frames_from_data(mx, d) -> Frames:
  """:class:`Frames` of MJX data after ``mjx.kinematics`` and ``mjx.com_pos`` (every body and dof)."""
  root = np.asarray(mx.body_rootid)
  bodies = range(mx.nbody)
  return Frames({b: d.xpos[b] for b in bodies}, {b: d.xmat[b] for b in bodies},
                {b: d.subtree_com[int(root[b])] for b in bodies},
                {i: d.cdof[i] for i in range(mx.nv)})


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


def tendon_state(mx, frames: Frames, qpos, tendons, dofs) -> TendonState:
  """Lengths and moment arms ``ten_J[tendons][:, dofs]`` at one configuration (see the module
  docstring; :func:`supported` must hold).

  Each wrap is solved in its geom's frame, where a site on the geom's own body has constant
  coordinates; lengths are frame-independent, and only segments between two bodies (which alone
  have a moment) are placed in the world. Every point is computed from its own body's pose and the
  points are stacked (no gathers from batched arrays: vmapped, those cost several times the
  arithmetic on XLA:CPU); static metadata is reordered instead of results. The wraps of a kind
  are solved together on stacked points (one program per kind: per wrap, the program and its
  compile time would grow with the wraps); the moments are summed on 3-tuples of scalars
  (:mod:`ftm_jax.geometry.vec3`) and packed by one concatenate.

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
  dtype = qpos.dtype
  paths = _paths(mx, tendons)
  site_body, geom_body = np.asarray(mx.site_bodyid), np.asarray(mx.geom_bodyid)
  n_rows = len(tendons)

  placed = {}

  def world(s):  # site s in the world frame (each site placed once)
    s = int(s)
    if s not in placed:
      b = int(site_body[s])
      placed[s] = frames.xpos[b] + frames.xmat[b] @ mx.site_pos[s]
    return placed[s]

  lengths = []  # (rows, values) to add
  ends = []     # moment segments: (p, q, body of p, body of q, row, 1 / divisor, active or None)
  if len(paths.pairs):
    a, b = paths.pairs[:, 0], paths.pairs[:, 1]
    pa, pb = [world(s) for s in a], [world(s) for s in b]
    lengths.append((paths.pair_row, jnp.linalg.norm(jnp.stack(pb) - jnp.stack(pa), axis=-1)
                    / paths.pair_div))
    for i in np.flatnonzero(site_body[a] != site_body[b]):
      ends.append((vec3.vec(pa[i]), vec3.vec(pb[i]), int(site_body[a[i]]), int(site_body[b[i]]),
                   int(paths.pair_row[i]), 1.0 / float(paths.pair_div[i]), None))
  if len(paths.wraps):
    has_side = paths.wraps[:, 3] >= 0
    side_all = np.where(has_side, paths.wraps[:, 3], paths.wraps[:, 0])  # no side site: unused
    gb_all = geom_body[paths.wraps[:, 1]]
    # wraps whose sites all sit on the geom's body are the same at every configuration: solved
    # apart, so that they stay outside the batch; wraps are grouped (cylinders, spheres) x
    # (constant, moving) and the static arrays put in that order
    on_one_body = ((site_body[paths.wraps[:, 0]] == gb_all)
                   & (site_body[paths.wraps[:, 2]] == gb_all) & (site_body[side_all] == gb_all))
    groups = [np.flatnonzero((paths.wrap_sphere == sphere) & (on_one_body == const))
              for sphere in (False, True) for const in (True, False)]
    kinds = [sphere for sphere in (False, True) for _ in (True, False)]
    order = np.concatenate(groups)
    w, side, has_side = paths.wraps[order], side_all[order], has_side[order]
    row, div = paths.wrap_row[order], paths.wrap_div[order]
    g = w[:, 1]
    gb = geom_body[g]
    qg = rigid.quat_mats(mx.geom_quat[g])  # the geoms' orientations in their bodies' frames

    def local(s, k):  # site s in the frame of wrap k's geom
      if site_body[s] == gb[k]:  # constant: Q_g^T (site_pos - geom_pos)
        return qg[k].T @ (mx.site_pos[int(s)] - mx.geom_pos[int(g[k])])
      b = int(gb[k])  # Q_g^T (R_gb^T (x_site - x_gb) - geom_pos)
      return qg[k].T @ (frames.xmat[b].T @ (world(s) - frames.xpos[b]) - mx.geom_pos[int(g[k])])

    size = mx.geom_size[g, 0]
    p0, p1, wl, t0, t1 = [], [], [], [], []
    at = 0
    for sphere, group in zip(kinds, groups):
      k = np.arange(at, at + group.size)
      at += group.size
      if not k.size:
        continue
      a0 = jnp.stack([jnp.asarray(local(w[i, 0], i), dtype) for i in k])
      a1 = jnp.stack([jnp.asarray(local(w[i, 2], i), dtype) for i in k])
      sd = jnp.stack([jnp.asarray(local(side[i], i), dtype) for i in k])
      res = wrapping.wrap_local(a0, a1, sd, size[k], jnp.asarray(has_side[k]), sphere)
      for out, v in zip((p0, p1, wl, t0, t1), (a0, a1) + tuple(res)):
        out.append(v)
    p0, p1, wl, t0, t1 = (jnp.concatenate(x) for x in (p0, p1, wl, t0, t1))
    wrapped = wl >= 0
    norm = lambda v: jnp.linalg.norm(v, axis=-1)
    seg = jnp.where(wrapped, norm(t0 - p0) + wl + norm(p1 - t1), norm(p1 - p0))
    lengths.append((row, seg / div))
    # segments between bodies, in the world: s0 -> s1 unwrapped, s0 -> t0 and t1 -> s1 wrapped
    b0, b1 = site_body[w[:, 0]], site_body[w[:, 2]]

    def on_geom(t, k):  # wrap k's tangent point t (its geom's frame) in the world
      b = int(gb[k])
      return frames.xpos[b] + frames.xmat[b] @ (mx.geom_pos[int(g[k])] + qg[k] @ t[k])
    for mv, p, bp, q, bq, active in (
        (b0 != b1, lambda k: world(w[k, 0]), b0, lambda k: world(w[k, 2]), b1, lambda k: ~wrapped[k]),
        (b0 != gb, lambda k: world(w[k, 0]), b0, lambda k: on_geom(t0, k), gb, lambda k: wrapped[k]),
        (gb != b1, lambda k: on_geom(t1, k), gb, lambda k: world(w[k, 2]), b1, lambda k: wrapped[k])):
      for i in np.flatnonzero(mv):
        ends.append((vec3.vec(p(i)), vec3.vec(q(i)), int(bp[i]), int(bq[i]), int(row[i]),
                     1.0 / float(div[i]), active(i)))
  entries = _moments(mx, frames, dofs, n_rows, ends)
  length = jnp.zeros((n_rows,), dtype)
  for rows_, values in lengths:
    scatter = np.zeros((n_rows, len(rows_)))
    scatter[rows_, np.arange(len(rows_))] = 1.0
    length = length + jnp.asarray(scatter, dtype) @ values.astype(dtype)
  col = {int(i): c for c, i in enumerate(dofs)}
  for r, qadr, dadr, coef in paths.fixed:
    length = length.at[r].add(coef * qpos[qadr])
    if dadr in col:
      entries[r, col[dadr]] = coef
  moment = vec3.pack([entries.get((r, c), 0.0) for r in range(n_rows) for c in range(len(dofs))],
                     dtype).reshape(n_rows, len(dofs))
  return TendonState(length, moment)


def _moments(mx, frames, dofs, n_rows, ends) -> dict:
  """``ten_J[:, dofs]`` of straight segments between two bodies, as a dict ``(row, column) ->
  scalar`` of the entries that are not structurally 0.

  A segment p -> q of unit direction ``u`` contributes at its end q the 6-vector
  ``[(q - c) x u, u] / div`` and at p its negative (``c`` its body's tree reference point), where
  it is ``active``; the moment of dof i on tendon r is ``cdof_i`` against the sum of row r's
  6-vectors on the bodies dof i moves (its body and its descendants).

  Args:
    mx: MJX model.
    frames: :class:`Frames`.
    dofs: (D,) the dof ids of the columns.
    n_rows: the number of rows.
    ends: ``(p, q, body of p, body of q, row, 1 / divisor, active or None)`` per segment.
  """
  cells = {}  # (body, row) -> summed 6-vector of its ends

  def put(body, row, w, v):
    if (body, row) in cells:
      w0, v0 = cells[body, row]
      w, v = vec3.add(w0, w), vec3.add(v0, v)
    cells[body, row] = (w, v)
  for p, q, bp, bq, row, inv, active in ends:
    dif = vec3.sub(q, p)
    n = vec3.norm(dif)
    small = n < _MINVAL
    u = vec3.where(small, (1.0, 0.0, 0.0), vec3.scale(1.0 / jnp.where(small, 1.0, n), dif))
    s = inv if active is None else jnp.where(active, inv, 0.0)
    u = vec3.scale(s, u)
    for x, body, sign in ((q, bq, 1.0), (p, bp, -1.0)):
      w = vec3.cross(vec3.sub(x, vec3.vec(frames.ref[body])), u)
      put(body, row, vec3.scale(sign, w), vec3.scale(sign, u))
  moves = {c: _ancestor_dofs(mx, c[0], dofs) for c in cells}
  cdof = {}
  out = {}
  for (body, row), (w, v) in cells.items():
    for i in np.flatnonzero(moves[body, row]):
      d = int(dofs[i])
      if d not in cdof:
        cdof[d] = (vec3.vec(frames.cdof[d][:3]), vec3.vec(frames.cdof[d][3:]))
      term = vec3.dot(cdof[d][0], w) + vec3.dot(cdof[d][1], v)
      out[row, int(i)] = out[row, int(i)] + term if (row, int(i)) in out else term
  return out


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
