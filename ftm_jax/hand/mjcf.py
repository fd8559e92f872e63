"""What a compiled MJCF model says about a finger: its joint couplings, its actuated inputs and their
force limits, and its passive springs.

* Couplings (:func:`joint_coupling`): every active ``<equality><joint>`` between two of the finger's
  joints (``q1 - q1_0 = sum_i a_i (q2 - q2_0)^i``, MuJoCo's quartic about the reference
  configuration) makes joint1 dependent; every active ``<equality><tendon>`` between fixed tendons
  whose joints are the finger's, with a linear polynomial, makes its most distal free joint
  dependent. Other equalities on the finger's joints or bodies (non-linear tendon equalities,
  spatial tendons, connect, weld) are refused, naming the equality.
* Inputs (:func:`inputs`): the MJCF actuators acting on the finger (``coupling = "mjcf"``), or the
  tendons and actuators a spec names. A tendon input pulled with force f >= 0 gives joint torque
  ``-gear ten_J^T f`` (flexion shortens a flexor: its moment arms ``dL/dq`` are negative), a joint
  input ``gear f``. Limits: an actuator's ``forcerange`` when it is force-limited (for a tendon,
  ``f = -actuator force``), intersected with the tendon's or joint's ``actuatorfrcrange``; else the
  spec must give them.
* Passive torques (:func:`has_springs`): tendon springs (stiffness about springlength, two-sided,
  with MuJoCo's deadband) and joint springs (stiffness about springref), as MuJoCo's
  ``qfrc_passive`` at zero velocity.

References:
  MuJoCo documentation, "XML Reference": equality/joint, equality/tendon, tendon, actuator.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from ftm_jax.errors import FtmError
from ftm_jax.hand.chain import Dependent, Input, JointCoupling

_JOINT = int(mujoco.mjtEq.mjEQ_JOINT)
_TENDON = int(mujoco.mjtEq.mjEQ_TENDON)
_TRN_JOINT = int(mujoco.mjtTrn.mjTRN_JOINT)
_TRN_TENDON = int(mujoco.mjtTrn.mjTRN_TENDON)
_WRAP_JOINT = int(mujoco.mjtWrap.mjWRAP_JOINT)


def name(m, obj, i) -> str:
  return mujoco.mj_id2name(m, obj, int(i)) or f"#{int(i)}"


def _eq_name(m, e):
  label = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_EQUALITY, int(e))
  return f"equality {label!r}" if label else f"equality #{int(e)}"


def fixed_tendon_joints(m, t) -> dict[int, float] | None:
  """Joint id -> coefficient of a fixed tendon (``L = sum coef q``), or None for a spatial tendon."""
  adr, num = int(m.tendon_adr[t]), int(m.tendon_num[t])
  out = {}
  for w in range(adr, adr + num):
    if int(m.wrap_type[w]) != _WRAP_JOINT:
      return None
    out[int(m.wrap_objid[w])] = out.get(int(m.wrap_objid[w]), 0.0) + float(m.wrap_prm[w])
  return out


def joint_coupling(m, joint_ids, *, source=None, finger=None) -> JointCoupling | None:
  """The coupling of a finger's joints by the MJCF's active equality constraints (None: none).

  Args:
    m: the compiled model.
    joint_ids: the finger's joint ids, proximal to distal.
    source: the spec file (for messages).
    finger: the finger's name (for messages).

  Returns:
    A :class:`~ftm_jax.hand.chain.JointCoupling`, or None when no equality involves the finger.

  Raises:
    FtmError: naming the equality, for one this cannot represent (it couples the finger to joints
      of no finger, is non-linear between tendons, involves a spatial tendon, or is circular).
  """
  pos = {int(j): i for i, j in enumerate(joint_ids)}
  qpos0 = np.asarray(m.qpos0, np.float64)
  deps = {}
  for e in range(m.neq):
    if not bool(m.eq_active0[e]):
      continue
    kind, o1, o2 = int(m.eq_type[e]), int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
    coef = [float(x) for x in m.eq_data[e, :5]]
    where = _eq_name(m, e)
    if kind == _JOINT:
      if o1 not in pos and (o2 < 0 or o2 not in pos):
        continue
      if o1 not in pos or (o2 >= 0 and o2 not in pos):
        raise FtmError(f"{where} couples joint {name(m, mujoco.mjtObj.mjOBJ_JOINT, o1)!r} with "
                       f"{name(m, mujoco.mjtObj.mjOBJ_JOINT, o2)!r}, which is not a joint of this "
                       "finger: give both joints to the same finger", source=source, finger=finger,
                       field="joints")
      j1 = pos[o1]
      if j1 in deps:
        raise FtmError(f"{where} constrains joint {name(m, mujoco.mjtObj.mjOBJ_JOINT, o1)!r}, which "
                       "another equality already constrains", source=source, finger=finger,
                       field="joints")
      ref1 = qpos0[int(m.jnt_qposadr[o1])]
      if o2 < 0:
        deps[j1] = Dependent(j1, -1, (), offset=ref1 + coef[0], origin=where)
      else:
        ref2 = qpos0[int(m.jnt_qposadr[o2])]
        while len(coef) > 1 and coef[-1] == 0.0:
          coef.pop()
        deps[j1] = Dependent(j1, pos[o2], tuple(coef), offset=ref1, source_ref=ref2, origin=where)
    elif kind == _TENDON:
      t1 = fixed_tendon_joints(m, o1)
      t2 = fixed_tendon_joints(m, o2) if o2 >= 0 else {}
      touched = set(t1 or {}) | set(t2 or {})
      if not touched & set(pos) and t1 is not None and t2 is not None:
        continue
      if t1 is None or t2 is None:
        raise FtmError(f"{where} involves a spatial tendon: only equalities between fixed tendons "
                       "(linear in the joints) are supported", source=source, finger=finger,
                       field="joints")
      if any(c != 0.0 for c in coef[2:]):
        raise FtmError(f"{where} is a non-linear polynomial of tendon lengths: only linear tendon "
                       "equalities are supported (a non-linear one has no explicit solution for "
                       "one joint)", source=source, finger=finger, field="joints")
      outside = [j for j in touched if j not in pos]
      if outside:
        raise FtmError(f"{where} involves joint {name(m, mujoco.mjtObj.mjOBJ_JOINT, outside[0])!r}, "
                       "which is not a joint of this finger", source=source, finger=finger,
                       field="joints")
      # L1 - L1_0 = a0 + a1 (L2 - L2_0)  with  L = sum_j c_j q_j:  sum_j w_j q_j = rhs
      w = {pos[j]: c for j, c in t1.items()}
      for j, c in t2.items():
        w[pos[j]] = w.get(pos[j], 0.0) - coef[1] * c
      l0 = lambda t: sum(c * qpos0[int(m.jnt_qposadr[j])] for j, c in t.items())
      rhs = l0(t1) + coef[0] - coef[1] * l0(t2)
      free = [p for p in sorted(w, reverse=True) if abs(w[p]) > 1e-12 and p not in deps]
      if not free:
        raise FtmError(f"{where} constrains no joint that is still free", source=source,
                       finger=finger, field="joints")
      p = free[0]  # the most distal joint of the relation becomes dependent
      deps[p] = Dependent(p, -1, (), offset=rhs / w[p],
                          linear=tuple((j, -c / w[p]) for j, c in sorted(w.items())
                                       if j != p and abs(c) > 0.0), origin=where)
    else:
      bodies = {int(m.jnt_bodyid[j]) for j in pos}
      if kind in (int(mujoco.mjtEq.mjEQ_CONNECT), int(mujoco.mjtEq.mjEQ_WELD)) and (
          o1 in bodies or o2 in bodies):
        raise FtmError(f"{where} (connect/weld) acts on a body of this finger: closed kinematic "
                       "loops are not supported", source=source, finger=finger, field="joints")
  if not deps:
    return None
  order, done = [], set()
  free = tuple(i for i in range(len(joint_ids)) if i not in deps)
  done.update(free)

  def needs(d):
    return ({d.source} if d.source >= 0 else set()) | {j for j, _ in d.linear}
  pending = dict(deps)
  while pending:
    ready = [i for i, d in pending.items() if needs(d) <= done]
    if not ready:
      raise FtmError(f"the equalities {[d.origin for d in pending.values()]} depend on each other "
                     "in a circle", source=source, finger=finger, field="joints")
    for i in sorted(ready):
      order.append(pending.pop(i))
      done.add(i)
  return JointCoupling(free=free, dependent=tuple(order))


class InputLimits(NamedTuple):
  """The force limits the MJCF gives each input (NaN where it gives none)."""
  lower: np.ndarray
  upper: np.ndarray


def _tendon_touches(m, t, dofs, samples) -> bool:
  """True if tendon t has a nonzero moment arm on any of the dofs at any of the sample configurations
  (fixed tendons: by their joints)."""
  fixed = fixed_tendon_joints(m, t)
  if fixed is not None:
    return any(int(m.jnt_dofadr[j]) in dofs and c != 0.0 for j, c in fixed.items())
  d = mujoco.MjData(m)
  dense = np.zeros((m.ntendon, m.nv))
  for qpos in samples:
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    mujoco.mj_tendon(m, d)
    mujoco.mju_sparse2dense(dense, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
    if np.any(np.abs(dense[t, list(dofs)]) > 0.0):
      return True
  return False


def inputs(m, joint_ids, *, mode="mjcf", tendons=(), actuators=(), samples=(), source=None,
           finger=None) -> tuple[tuple[Input, ...], InputLimits]:
  """A finger's actuated inputs and the limits the MJCF gives them.

  Args:
    m: the compiled model.
    joint_ids: the finger's joint ids.
    mode: ``"mjcf"`` (every actuator acting on the finger's joints, in actuator order) or
      ``"named"`` (exactly ``tendons`` then ``actuators``).
    tendons: names of MJCF tendons (``"named"``): inputs pulled by the tendon's own actuator if it
      has one (its gear and limits), else gear 1 and the spec's limits.
    actuators: names of MJCF actuators (``"named"``) on the finger's joints or on tendons.
    samples: full configurations at which spatial tendons are checked for moment arms on the finger.
    source: spec file (messages).
    finger: finger name (messages).

  Returns:
    ``(inputs, limits)``.

  Raises:
    FtmError: an unknown name, an actuator of another kind of transmission, or none at all.
  """
  pos = {int(j): i for i, j in enumerate(joint_ids)}
  dofs = {int(m.jnt_dofadr[j]) for j in joint_ids}
  out, lo, hi = [], [], []

  def add_actuator(a):
    trn, target = int(m.actuator_trntype[a]), int(m.actuator_trnid[a, 0])
    gear = float(m.actuator_gear[a, 0])
    label = name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
    frc = m.actuator_forcerange[a] if bool(m.actuator_forcelimited[a]) else (np.nan, np.nan)
    if trn == _TRN_JOINT:
      if target not in pos:
        raise FtmError(f"actuator {label!r} drives joint "
                       f"{name(m, mujoco.mjtObj.mjOBJ_JOINT, target)!r}, not a joint of this finger",
                       source=source, finger=finger, field="actuators")
      lower, upper = float(frc[0]), float(frc[1])
      if bool(m.jnt_actfrclimited[target]):
        lower = np.nanmax([lower, m.jnt_actfrcrange[target, 0]])
        upper = np.nanmin([upper, m.jnt_actfrcrange[target, 1]])
      out.append(Input("joint", pos[target], gear, label))
    elif trn == _TRN_TENDON:
      # f = -(actuator force): pulling is positive
      lower, upper = -float(frc[1]), -float(frc[0])
      if bool(m.tendon_actfrclimited[target]):
        lower = np.nanmax([lower, -m.tendon_actfrcrange[target, 1]])
        upper = np.nanmin([upper, -m.tendon_actfrcrange[target, 0]])
      out.append(Input("tendon", target, gear, label))
    else:
      raise FtmError(f"actuator {label!r} has a transmission other than a joint or a tendon",
                     source=source, finger=finger, field="actuators")
    lo.append(lower)
    hi.append(upper)

  if mode == "mjcf":
    for a in range(m.nu):
      trn, target = int(m.actuator_trntype[a]), int(m.actuator_trnid[a, 0])
      if (trn == _TRN_JOINT and target in pos) or (
          trn == _TRN_TENDON and _tendon_touches(m, target, dofs, samples)):
        add_actuator(a)
    if not out:
      raise FtmError("no MJCF actuator acts on this finger's joints (coupling = \"mjcf\"); name its "
                     "tendons (tendons = [...]) and give their force limits", source=source,
                     finger=finger, field="coupling")
  else:
    for t_name in tendons:
      t = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, t_name)
      if t < 0:
        raise FtmError(f"unknown tendon {t_name!r} (not in the MJCF)", source=source,
                       finger=finger, field="tendons")
      acts = [a for a in range(m.nu) if int(m.actuator_trntype[a]) == _TRN_TENDON
              and int(m.actuator_trnid[a, 0]) == t]
      if acts:
        add_actuator(acts[0])
      else:
        out.append(Input("tendon", t, 1.0, t_name))
        lower, upper = np.nan, np.nan
        if bool(m.tendon_actfrclimited[t]):
          lower, upper = -float(m.tendon_actfrcrange[t, 1]), -float(m.tendon_actfrcrange[t, 0])
        lo.append(lower)
        hi.append(upper)
    for a_name in actuators:
      a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a_name)
      if a < 0:
        raise FtmError(f"unknown actuator {a_name!r} (not in the MJCF)", source=source,
                       finger=finger, field="actuators")
      add_actuator(a)
    if not out:
      raise FtmError("no input given: name the finger's tendons or actuators", source=source,
                     finger=finger, field="tendons")
  return tuple(out), InputLimits(np.asarray(lo, np.float64), np.asarray(hi, np.float64))


def has_springs(m, joint_ids, inputs_, samples=()) -> bool:
  """True if a joint of the finger has stiffness, or a tendon with stiffness acts on it."""
  if np.any(np.asarray(m.jnt_stiffness)[list(joint_ids)] != 0.0):
    return True
  dofs = {int(m.jnt_dofadr[j]) for j in joint_ids}
  return any(float(m.tendon_stiffness[t]) != 0.0 and _tendon_touches(m, t, dofs, samples)
             for t in range(m.ntendon))


class Routing(NamedTuple):
  """The routing elements of a finger's actuated tendons: what moves its moment arms.

  Attributes:
    sites: ids of the sites its spatial tendons pass through (not side sites), in path order, each
      once.
    geoms: ids of the sphere and cylinder geoms its spatial tendons wrap around, each once.
  """
  sites: tuple[int, ...]
  geoms: tuple[int, ...]


_WRAP_SITE = int(mujoco.mjtWrap.mjWRAP_SITE)
_WRAP_GEOMS = (int(mujoco.mjtWrap.mjWRAP_SPHERE), int(mujoco.mjtWrap.mjWRAP_CYLINDER))


def routing(m, inputs_) -> Routing:
  """The sites and wrapping geoms on the paths of a finger's tendon inputs (:class:`Routing`).

  Args:
    m: the compiled ``mujoco.MjModel``.
    inputs_: the finger's :class:`~ftm_jax.hand.chain.Input` s (joint inputs and fixed tendons have
      no routing elements).

  Returns:
    The :class:`Routing` (empty tuples when there is none).
  """
  sites, geoms = [], []
  for inp in inputs_ or ():
    if inp.kind != "tendon":
      continue
    adr, num = int(m.tendon_adr[inp.index]), int(m.tendon_num[inp.index])
    for w in range(adr, adr + num):
      kind, obj = int(m.wrap_type[w]), int(m.wrap_objid[w])
      if kind == _WRAP_SITE and obj not in sites:
        sites.append(obj)
      elif kind in _WRAP_GEOMS and obj not in geoms:
        geoms.append(obj)
  return Routing(tuple(sites), tuple(geoms))
