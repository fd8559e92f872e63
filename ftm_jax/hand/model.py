"""Hands: an MJCF model plus a finger specification per finger, in one hand frame.

``load_hand("shadow")`` loads the bundled Shadow Hand (``assets/mjcf/shadow_hand.xml`` with its spec);
``load_hand(path)`` loads a user's spec file, which points at the user's MJCF.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import importlib.resources
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import jax
import mujoco
import numpy as np

from ftm_jax import cache
from ftm_jax.errors import FtmError
from ftm_jax.hand import actuation, mjcf, rigid, tendons
from ftm_jax.hand.chain import FingerChain, HandFrame
from ftm_jax.hand.mjcf_assets import compile_model
from ftm_jax.hand.mjx_import import mjx
from ftm_jax.hand.spec_file import FingerEntry, HandSpecFile, read_spec
from ftm_jax.metrics.spec import FingerSpec

BUNDLED = {"shadow": "mjcf/shadow_hand.toml"}
_SCALAR_JOINTS = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


@dataclass(frozen=True)
class Finger:
  """A finger of a hand.

  Attributes:
    name: finger name.
    joint_names: joint names, proximal to distal (the order of q, of C's rows and of the limits).
    spec: the core engine's :class:`FingerSpec` (coupling, limits, FMV, directions, weights).
    chain: its static :class:`~ftm_jax.hand.chain.FingerChain` (joint addresses, fingertip).
  """
  name: str
  joint_names: tuple[str, ...]
  spec: FingerSpec
  chain: FingerChain

  @property
  def num_joints(self) -> int:
    return len(self.joint_names)

  @property
  def qpos_adr(self) -> np.ndarray:
    """(m,) indices of the joints in the model's qpos."""
    return np.asarray(self.chain.qpos_adr)

  @property
  def dof_adr(self) -> np.ndarray:
    """(m,) indices of the joints in the model's qvel (columns of the Jacobian)."""
    return np.asarray(self.chain.dof_adr)

  @property
  def tip_body(self) -> int:
    return self.chain.tip_body

  @property
  def tip_offset(self) -> np.ndarray:
    """(3,) fingertip position in the tip body's frame (m)."""
    return np.asarray(self.chain.tip_offset, np.float64)

  @property
  def q_min(self) -> np.ndarray:
    return np.asarray(self.spec.q_min)

  @property
  def q_max(self) -> np.ndarray:
    return np.asarray(self.spec.q_max)


def model_fingerprint(m: mujoco.MjModel) -> str:
  """SHA-256 of a compiled model's binary form: equal for equal models, whatever object holds it."""
  buf = np.empty(mujoco.mj_sizeModel(m), np.uint8)
  mujoco.mj_saveModel(m, None, buf)
  return hashlib.sha256(buf.tobytes()).hexdigest()


@dataclass(frozen=True, eq=False)
class Hand:
  """A hand: its compiled MuJoCo model, its fingers by name and its hand frame.

  ``world = frame_rotation @ x_hand + frame_origin``; everything ftm_jax returns is in the hand frame.
  A Hand is immutable and holds no compiled programs: those live in :mod:`ftm_jax.cache`, keyed by
  the hand's static chains, so every Hand with the same chains shares them.

  Attributes:
    name: hand name.
    source: the spec file it was loaded from.
    mjcf: the MJCF file.
    mj_model: the compiled ``mujoco.MjModel`` (treat as read-only).
    fingers: finger name -> :class:`Finger`, in spec order.
    frame_rotation: (3, 3) hand-frame axes in world coordinates.
    frame_origin: (3,) hand-frame origin in world coordinates.
    qpos0: (nq,) reference configuration; joints outside the fingers stay there.
    spec_text: the spec file's text, recorded in maps.
    fingerprint: :func:`model_fingerprint` of ``mj_model``.
  """
  name: str
  source: Path
  mjcf: Path
  mj_model: mujoco.MjModel
  fingers: dict[str, Finger]
  frame_rotation: np.ndarray
  frame_origin: np.ndarray
  qpos0: np.ndarray
  spec_text: str = field(repr=False, default="")
  fingerprint: str = field(repr=False, default="")

  def __post_init__(self):
    if not self.fingerprint:
      object.__setattr__(self, "fingerprint", model_fingerprint(self.mj_model))

  @property
  def frame(self) -> HandFrame:
    """The static :class:`~ftm_jax.hand.chain.HandFrame` (qpos0, frame) that programs close over."""
    return HandFrame.of(self.qpos0, self.frame_rotation, self.frame_origin)

  def chains(self, names=None) -> tuple[FingerChain, ...]:
    """The :class:`~ftm_jax.hand.chain.FingerChain` of the named fingers (default: all)."""
    names = tuple(self.fingers) if names is None else names
    return tuple(self.finger(n).chain for n in names)

  @property
  def mjx_model(self):
    """The MJX model in JAX's current default float type (collisions switched off: no step here
    needs them), put on the device once per model and dtype (:mod:`ftm_jax.cache`): this process's
    first device (in a multi-process run, MJX's default, ``jax.devices()[0]``, is process 0's)."""
    dtype = str(jax.numpy.result_type(float))

    def build():
      with jax.ensure_compile_time_eval():
        return mjx().put_model(_kinematic_copy(self.mj_model), device=jax.local_devices()[0])
    return cache.program(("hand.mjx_model", self.fingerprint, dtype), build)

  def finger(self, name: str) -> Finger:
    if name not in self.fingers:
      raise FtmError(f"unknown finger {name!r}; this hand has {list(self.fingers)}",
                     source=self.source)
    return self.fingers[name]

  def __repr__(self):
    return f"Hand({self.name!r}, fingers={list(self.fingers)}, mjcf={str(self.mjcf)!r})"


def _kinematic_copy(m: mujoco.MjModel) -> mujoco.MjModel:
  """A copy of ``m`` without collisions (MJX refuses some geom pairs, and no step here needs them)."""
  out = copy.deepcopy(m)
  out.geom_contype[:] = 0
  out.geom_conaffinity[:] = 0
  return out


def bundled_spec_path(name: str) -> Path:
  """Path of a bundled hand's spec (works for editable and normal installs)."""
  if name not in BUNDLED:
    raise FtmError(f"unknown bundled hand {name!r}; bundled: {sorted(BUNDLED)}")
  try:
    res = importlib.resources.files("ftm_jax.assets").joinpath(BUNDLED[name])
  except ModuleNotFoundError:  # running from a source tree that is not installed
    res = Path(__file__).resolve().parents[2] / "assets" / BUNDLED[name]
  return Path(str(res))


def _name2id(m, kind, name):
  return mujoco.mj_name2id(m, kind, name)


def _actuator_torque_limits(m, joint_ids, path, finger):
  """Per-joint torque limits from the MJCF actuators acting on each joint (torque_from="actuators").

  An actuator on a joint contributes ``forcerange * gear``; one on a fixed tendon contributes
  ``forcerange * gear * coef`` to each joint of the tendon (joints treated as independent, as the
  paper does).
  """
  lo = np.zeros(len(joint_ids))
  hi = np.zeros(len(joint_ids))
  for a in range(m.nu):
    if not m.actuator_forcelimited[a]:
      continue
    frc = m.actuator_forcerange[a]
    gear = m.actuator_gear[a, 0]
    trn, target = int(m.actuator_trntype[a]), int(m.actuator_trnid[a, 0])
    contrib = {}
    if trn == int(mujoco.mjtTrn.mjTRN_JOINT):
      contrib[int(target)] = gear
    elif trn == int(mujoco.mjtTrn.mjTRN_TENDON):
      adr, num = m.tendon_adr[target], m.tendon_num[target]
      for w in range(adr, adr + num):
        if int(m.wrap_type[w]) == int(mujoco.mjtWrap.mjWRAP_JOINT):
          contrib[int(m.wrap_objid[w])] = gear * m.wrap_prm[w]
    for k, j in enumerate(joint_ids):
      if j in contrib:
        c = contrib[j]
        lo[k] += min(frc[0] * c, frc[1] * c)
        hi[k] += max(frc[0] * c, frc[1] * c)
  missing = [k for k in range(len(joint_ids)) if not hi[k] > lo[k]]
  if missing:
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, joint_ids[k]) for k in missing]
    raise FtmError(f"no force-limited actuator drives joint(s) {names}", source=path,
                   finger=finger, field="torque_from")
  return lo, hi


#: FingerSpec's words for tendon limits -> a torque-driven finger's (the fields the user wrote).
_TORQUE_WORDS = (("f_min", "torque_min"), ("f_max", "torque_max"), ("every tendon", "every joint"),
                 ("per tendon", "per joint"), ("tendon forces", "joint torques"),
                 ("tendon", "joint"))


def _in_torque_words(e: FtmError, entry: FingerEntry) -> FtmError:
  """FingerSpec's error about f_min / f_max, reworded for a torque-driven finger: its limits are the
  spec's ``torque_min`` / ``torque_max`` (or, with ``torque_from = "actuators"``, the MJCF
  actuators'), one per joint, and it has no tendons."""
  fld, words = e.field, e.message
  if fld in ("f_min", "f_max"):
    if entry.torque_from == "actuators":
      fld = "torque_from"
      words = f"the actuators' torque limits (forcerange x gear): {words}"
    else:
      fld = "torque_min" if fld == "f_min" else "torque_max"
  for old, new in _TORQUE_WORDS:
    words = words.replace(old, new)
  return FtmError(words, source=e.source, finger=e.finger, field=fld)


def _build_finger(m, entry: FingerEntry, path) -> Finger:
  name = entry.name
  jids = []
  for j in entry.joints:
    jid = _name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)
    if jid < 0:
      raise FtmError(f"unknown joint {j!r} (not in the MJCF)", source=path, finger=name,
                     field="joints")
    if int(m.jnt_type[jid]) not in _SCALAR_JOINTS:
      raise FtmError(f"joint {j!r} is not a hinge or slide joint", source=path, finger=name,
                     field="joints")
    jids.append(jid)
  if len(set(jids)) != len(jids):
    raise FtmError("a joint is listed twice", source=path, finger=name, field="joints")
  if entry.tip_site is not None:
    sid = _name2id(m, mujoco.mjtObj.mjOBJ_SITE, entry.tip_site)
    if sid < 0:
      raise FtmError(f"unknown site {entry.tip_site!r} (not in the MJCF)", source=path,
                     finger=name, field="tip")
    tip_body = int(m.site_bodyid[sid])
    tip_offset = np.array(m.site_pos[sid], dtype=np.float64) + entry.tip_offset
  else:
    tip_body = _name2id(m, mujoco.mjtObj.mjOBJ_BODY, entry.tip_body)
    if tip_body < 0:
      raise FtmError(f"unknown body {entry.tip_body!r} (not in the MJCF)", source=path,
                     finger=name, field="tip")
    tip_offset = entry.tip_offset
  # one chain: root -> joint 1 -> ... -> joint m -> tip, with no unlisted joint in between
  path_bodies = [0, *rigid.ancestors(m.body_parentid, tip_body)[::-1]]  # world ... tip
  bodies = [int(m.jnt_bodyid[j]) for j in jids]
  pos = []
  for j, b in zip(entry.joints, bodies):
    if b not in path_bodies:
      raise FtmError(f"joint {j!r} does not move the fingertip (its body is not on the path from "
                     "the root to the tip): the joints are not one chain to the tip", source=path,
                     finger=name, field="joints")
    pos.append(path_bodies.index(b))
  if pos != sorted(pos):
    raise FtmError(f"joints {list(entry.joints)} are not in order from the root to the tip",
                   source=path, finger=name, field="joints")
  between = set(path_bodies[pos[0]:])
  for jid in range(m.njnt):
    if int(m.jnt_bodyid[jid]) in between and jid not in jids:
      other = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, jid)
      raise FtmError(f"joint {other!r} lies on the chain to the tip but is not listed: the joints "
                     "are not one chain to the tip", source=path, finger=name, field="joints")
  rng = np.array([m.jnt_range[j] for j in jids], dtype=np.float64)
  limited = np.array([bool(m.jnt_limited[j]) for j in jids])
  q_min = entry.q_min if entry.q_min is not None else rng[:, 0]
  q_max = entry.q_max if entry.q_max is not None else rng[:, 1]
  if (entry.q_min is None or entry.q_max is None) and not limited.all():
    bad = [entry.joints[k] for k in np.flatnonzero(~limited)]
    raise FtmError(f"joint(s) {bad} have no range in the MJCF; give q_min and q_max", source=path,
                   finger=name, field="q_min")
  chain = FingerChain(name=name, qpos_adr=tuple(int(m.jnt_qposadr[j]) for j in jids),
                      dof_adr=tuple(int(m.jnt_dofadr[j]) for j in jids), tip_body=int(tip_body),
                      tip_offset=tuple(float(x) for x in np.asarray(tip_offset, np.float64)))
  coupling = mjcf.joint_coupling(m, jids, source=path, finger=name) if entry.equalities else None
  if entry.inputs is None:
    if coupling is not None:
      raise FtmError(f"the MJCF couples this finger's joints ({coupling.dependent[0].origin}), "
                     "but a constant coupling matrix is written for independent joints: take the "
                     "moment arms from the MJCF (coupling = \"mjcf\", or tendons = [...]), or "
                     "set equalities = false to assess the joints as independent", source=path,
                     finger=name, field="coupling")
    f_min, f_max = entry.f_min, entry.f_max
    if entry.actuation == "torque" and entry.torque_from == "actuators":
      f_min, f_max = _actuator_torque_limits(m, jids, path, name)
    try:
      spec = FingerSpec(entry.coupling, f_min, f_max, entry.fmv, entry.directions, entry.weights,
                        q_min, q_max, actuation=entry.actuation, name=name, source=path,
                        constraints=getattr(entry, "constraints", None))
    except FtmError as e:
      if entry.actuation != "torque":
        raise
      raise _in_torque_words(e, entry) from None
    return Finger(name=name, joint_names=entry.joints, spec=spec, chain=chain)
  return _mjcf_finger(m, entry, jids, chain, coupling, q_min, q_max, path)


def _reference_configurations(m, jids, q_min, q_max, coupling):
  """Full configurations (qpos0 elsewhere) at 1/4, 1/2 and 3/4 of the finger's free ranges."""
  out = []
  for t in (0.5, 0.25, 0.75):
    qf = np.asarray(q_min + t * (np.asarray(q_max) - np.asarray(q_min)), np.float64)
    if coupling is not None:
      qf = np.asarray(coupling.expand(qf[np.asarray(coupling.free)]), np.float64)
    qpos = np.array(m.qpos0, np.float64)
    qpos[[int(m.jnt_qposadr[j]) for j in jids]] = qf
    out.append(qpos)
  return out


def reference_coupling(m, chain: FingerChain, qpos) -> np.ndarray:
  """``S^T C(q)`` (k, n) of a chain's MJCF inputs at a full configuration, from MuJoCo's C API."""
  d = mujoco.MjData(m)
  d.qpos[:] = qpos
  mujoco.mj_kinematics(m, d)
  mujoco.mj_comPos(m, d)
  mujoco.mj_tendon(m, d)
  dense = np.zeros((m.ntendon, m.nv))
  mujoco.mju_sparse2dense(dense, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
  dof = list(chain.dof_adr)
  cols = []
  for inp in chain.inputs:
    if inp.kind == "tendon":
      cols.append(-inp.gear * dense[inp.index, dof])
    else:
      cols.append(inp.gear * np.eye(len(dof))[inp.index])
  c = np.stack(cols, axis=1)
  if chain.coupling is None:
    return c
  qf = np.asarray(qpos)[list(chain.qpos_adr)]
  s_mat = np.asarray(jax.jacfwd(chain.coupling.expand)(
      np.asarray(chain.coupling.reduce(qf), np.float64)), np.float64)
  return s_mat.T @ c


def finger_reference_coupling(m, finger) -> np.ndarray:
  """The coupling an MJCF-driven finger's spec holds: ``S^T C(q)`` at the middle of its ranges (the
  other joints at ``qpos0``), from MuJoCo's C API on model ``m`` (e.g. a redesigned copy).

  Args:
    m: the compiled model.
    finger: a :class:`Finger` whose chain has MJCF inputs.

  Returns:
    (k, n) moment arms (m).
  """
  jids = [int(m.joint(j).id) for j in finger.joint_names]
  qpos = _reference_configurations(m, jids, finger.spec.q_min, finger.spec.q_max,
                                   finger.chain.coupling)[0]
  return reference_coupling(m, finger.chain, qpos)


def _mjcf_finger(m, entry, jids, chain, coupling, q_min, q_max, path) -> Finger:
  """A finger whose coupling matrix C(q) comes from the MJCF's tendons and actuators."""
  name = entry.name
  samples = _reference_configurations(m, jids, q_min, q_max, coupling)
  inputs, limits = mjcf.inputs(m, jids, mode=entry.inputs, tendons=entry.tendons,
                               actuators=entry.actuators, samples=samples, source=path,
                               finger=name)
  n = len(inputs)
  bounds = {}
  for key, given, mj in (("f_min", entry.f_min, limits.lower), ("f_max", entry.f_max, limits.upper)):
    if given is not None:
      v = np.asarray(given, np.float64).reshape(-1)
      if v.size not in (1, n):
        raise FtmError(f"expected a number or {n} numbers (one per input: "
                       f"{[i.name for i in inputs]}), got {v.size}", source=path, finger=name,
                       field=key)
      bounds[key] = np.broadcast_to(v, (n,)).copy()
    else:
      missing = [inputs[i].name for i in np.flatnonzero(np.isnan(mj))]
      if missing:
        raise FtmError(f"the MJCF gives no force limits for input(s) {missing} (no forcerange, "
                       f"no actuatorfrcrange): give {key} in the spec (N; N m for a joint "
                       "actuator)", source=path, finger=name, field=key)
      bounds[key] = np.asarray(mj, np.float64)
  passive = entry.passive if entry.passive is not None else mjcf.has_springs(m, jids, inputs,
                                                                                samples)
  springs = tuple(t for t in tendons.touching(m, chain.dof_adr)
                  if float(m.tendon_stiffness[t]) != 0.0) if passive else ()
  chain = dataclasses.replace(chain, coupling=coupling, inputs=inputs, passive=bool(passive),
                              springs=springs)
  c_ref = reference_coupling(m, chain, samples[0])
  spec = FingerSpec(c_ref, bounds["f_min"], bounds["f_max"], entry.fmv, entry.directions,
                    entry.weights, q_min, q_max, actuation="mjcf", name=name, source=path)
  return Finger(name=name, joint_names=entry.joints, spec=spec, chain=chain)


def compile_mjcf(mjcf, spec_path=None) -> mujoco.MjModel:
  """Compile an MJCF file with MuJoCo; meshes whose files are missing or are Git LFS pointers are
  left out with a warning unless a body's mass depends on them
  (:func:`ftm_jax.hand.mjcf_assets.compile_model`).

  Args:
    mjcf: the MJCF file.
    spec_path: the spec that names it (errors from MuJoCo name the spec and its ``mjcf`` field).

  Returns:
    The compiled model.

  Raises:
    FtmError: a body's mass depends on an unusable mesh (naming the body and the mesh), or
      MuJoCo's own message.
  """
  return compile_model(mjcf, source=spec_path or mjcf)[0]


def hand_from_spec(spec: HandSpecFile) -> Hand:
  """Compile a parsed spec's MJCF and build the :class:`Hand`.

  Args:
    spec: the parsed spec (:func:`~ftm_jax.hand.spec_file.read_spec`).

  Returns:
    The :class:`Hand`.

  Raises:
    FtmError: naming the file, the finger and the field for any problem with the spec or MJCF.
  """
  m = compile_mjcf(spec.mjcf, spec.path)
  fingers = {name: _build_finger(m, entry, spec.path) for name, entry in spec.fingers.items()}
  seen = {}
  for f in fingers.values():
    for j in f.joint_names:
      if j in seen:
        raise FtmError(f"joint {j!r} belongs to fingers {seen[j]!r} and {f.name!r}; fingers must "
                       "not share joints", source=spec.path, finger=f.name, field="joints")
      seen[j] = f.name
  d = mujoco.MjData(m)
  mujoco.mj_kinematics(m, d)
  if spec.frame_body is not None:
    bid = _name2id(m, mujoco.mjtObj.mjOBJ_BODY, spec.frame_body)
    if bid < 0:
      raise FtmError(f"unknown body {spec.frame_body!r} (not in the MJCF)", source=spec.path,
                     field="frame.body")
    rb, pb = d.xmat[bid].reshape(3, 3).copy(), d.xpos[bid].copy()
  else:
    rb, pb = np.eye(3), np.zeros(3)
  for f in fingers.values():  # an MJCF's actuation is assessed as it is: said plainly
    text = actuation.warning_text(actuation.actuation_report(f)) if f.spec.actuation == "mjcf" \
        else None
    if text:
      warnings.warn(f"{spec.path}: {text}", actuation.UnderactuatedWarning, stacklevel=3)
  return Hand(name=spec.name, source=spec.path, mjcf=spec.mjcf, mj_model=m, fingers=fingers,
              frame_rotation=rb @ spec.frame_rotation, frame_origin=rb @ spec.frame_origin + pb,
              qpos0=np.array(m.qpos0, dtype=np.float64),
              spec_text=spec.path.read_text(encoding="utf-8"))


def load_hand(name_or_path="shadow") -> Hand:
  """Load a bundled hand by name (``"shadow"``) or a user's hand spec file by path.

  Args:
    name_or_path: a bundled hand's name, or the path of a TOML hand spec.

  Returns:
    The :class:`Hand`.

  Raises:
    FtmError: naming the file, the finger and the field for any problem with the spec or MJCF.
  """
  key = str(name_or_path)
  if key in BUNDLED:
    return hand_from_spec(read_spec(bundled_spec_path(key)))
  path = Path(name_or_path)
  if not path.exists():
    raise FtmError(hand_not_found(key), source=path)
  return hand_from_spec(read_spec(path))


def hand_not_found(name_or_path: str) -> str:
  """What :func:`load_hand` says of a name that is neither a bundled hand nor an existing file.

  Args:
    name_or_path: what was given.

  Returns:
    The message: a bare name is "not a bundled hand (bundled: [...]) and not a file"; a path (a
    directory part or a ``.toml`` suffix) is "hand spec file not found", with the bundled names.
  """
  p = Path(name_or_path)
  if len(p.parts) <= 1 and not p.suffix:
    return f"not a bundled hand (bundled: {sorted(BUNDLED)}) and not a file"
  return f"hand spec file not found (and not a bundled hand name; bundled: {sorted(BUNDLED)})"
