"""The hand spec file (TOML): which MJCF, which joints make each finger, where each fingertip is, and
each finger's coupling, force limits, FMV, directions and weights.

Format (``schema = 1``)::

    schema = 1
    name = "my_hand"
    mjcf = "my_hand.xml"                 # relative to this file, or "menagerie:DIR/FILE.xml" in
                                         # the checkout $FTM_JAX_MENAGERIE names

    [frame]                              # the hand frame used for maps; all keys optional
    body = "palm"                        # frame given relative to this body at the reference pose
    rotation = [[1,0,0],[0,1,0],[0,0,1]] # columns: hand axes in that frame (x_body = R x_hand + o)
    origin = [0, 0, 0]

    [defaults]                           # any finger key, applied where a finger does not set it
    f_min = 0.5
    f_max = 100.0

    [fingers.index]
    joints = ["FFJ4", "FFJ3", "FFJ2", "FFJ1"]   # proximal to distal, one chain to the tip
    tip = { site = "ff_tip" }                   # or { body = "ffdistal", offset = [0, 0, 0.026] }
    coupling = "C4"                             # a preset (C4, C5) or an (m, n) matrix
    moment_arm = 0.01                           # metres per unit entry of coupling (default 1)
    f_min = 0.5                                 # N: scalar or one per tendon
    f_max = 100.0
    fmv = [0, 0, -1]                            # in the hand frame
    directions = "paper"                        # eq. 27 rotated to the FMV, or
                                                # { rings = 4, azimuths = 8 }, or a list of rows
    weights = [2, 1, 1, 1, 1, 1, 1, 1, 1]       # default: eq. 28 for "paper", solid angles for rings
    constraints = { A = [[1, 0, 0, 0, 1, 0, 0, 0]], b = [100.0] }  # optional shared actuators:
                                                # rows of A f <= b (N), one column per tendon
    q_min = [...]                               # optional: default the MJCF joint ranges
    q_max = [...]
    actuation = "tendon"                        # or "torque": then no coupling, and
    # torque_min = [...], torque_max = [...]    # N m per joint, or torque_from = "actuators"

    [fingers.thumb]                             # a finger driven by the MJCF's own routing
    joints = ["th_abd", "th_flex", "th_mcp", "th_ip"]
    tip = { site = "th_tip" }
    coupling = "mjcf"                           # C(q) from every MJCF actuator on the finger's
                                                # joints: -gear ten_J^T per tendon actuator,
                                                # gear e_j per joint actuator (re-evaluated at
                                                # every configuration); or name the inputs:
    # tendons = ["th1_tendon"]                  #   MJCF tendons pulled directly (no actuator)
    # actuators = ["th_abd_motor"]              #   MJCF actuators (tendon or joint)
    f_min = [-0.5, 0.0, 0.0]                    # one per input, in the order found (inspect
    f_max = [0.5, 40.0, 40.0]                   # lists it); default the actuators' forcerange
    passive = true                              # springs' torque as a bias (default: if any)
    equalities = true                           # joints coupled by MJCF equalities follow the
                                                # others: the finger has k independent
                                                # coordinates (default true)

Every numeric value must be a TOML number (``0.5``, not ``"0.5"``; ``true`` is not 1), finite, and
every table holds only the keys above; anything else is an :class:`~ftm_jax.errors.FtmError` naming
the file, the finger and the field as written (``torque_max`` for a torque-driven finger, never the
``f_max`` it becomes inside).

References:
  Li et al. 2024, eqs. 25-31 (the presets).
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ftm_jax.errors import FtmError
from ftm_jax.metrics import presets
from ftm_jax.metrics.directions import PAPER_WEIGHTS, hemisphere_directions

SCHEMA = 1
FINGER_KEYS = {
    "joints", "tip", "coupling", "moment_arm", "f_min", "f_max", "fmv", "directions", "weights",
    "q_min", "q_max", "actuation", "torque_min", "torque_max", "torque_from", "constraints",
    "tendons", "actuators", "passive", "equalities",
}
TOP_KEYS = {"schema", "name", "mjcf", "frame", "defaults", "fingers", "description"}
TIP_KEYS = {"site", "body", "offset"}
#: Most directions a { rings, azimuths } table may ask for. Building the set is a Python loop and
#: every metric's cost and every map's peak-force array grow linearly in r; the paper uses 9 and the
#: family's documented examples reach 65, so 4096 (64x that) only stops a typo (rings = 10000) from
#: building a set that takes minutes and gigabytes per map.
MAX_DIRECTIONS = 1 << 12


@dataclass(frozen=True)
class FingerEntry:
  """One finger as written in the spec, with defaults applied; arrays not yet checked against MJCF."""
  name: str
  joints: tuple[str, ...]
  tip_site: str | None
  tip_body: str | None
  tip_offset: np.ndarray
  coupling: np.ndarray | None
  f_min: Any
  f_max: Any
  fmv: np.ndarray
  directions: np.ndarray
  weights: np.ndarray
  q_min: np.ndarray | None
  q_max: np.ndarray | None
  actuation: str
  torque_from: str | None
  constraints: tuple | None = None  # (A (k, n), b (k,)): rows A f <= b, or None
  inputs: str | None = None  # "mjcf" (every MJCF actuator on the finger) or "named"; None: constant C
  tendons: tuple[str, ...] = ()  # "named": the MJCF tendons that drive the finger
  actuators: tuple[str, ...] = ()  # "named": the MJCF actuators that drive it
  passive: bool | None = None  # add the MJCF's spring torques to the bias (None: if it has springs)
  equalities: bool = True  # apply the MJCF's equality constraints among the finger's joints


@dataclass(frozen=True)
class HandSpecFile:
  """A parsed hand spec."""
  path: Path
  name: str
  mjcf: Path
  frame_body: str | None
  frame_rotation: np.ndarray
  frame_origin: np.ndarray
  fingers: dict[str, FingerEntry]
  raw: dict = field(repr=False)


def _err(msg, path, finger=None, fld=None):
  return FtmError(msg, source=path, finger=finger, field=fld)


def _is_number(v) -> bool:
  """An int or float as TOML gives them (a bool is not a number here, nor is a string of digits)."""
  return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_numbers(value, path, finger, fld):
  """Reject anything but a number or (nested, rectangular) lists of numbers, naming it."""
  def walk(v, depth):
    if _is_number(v):
      return ()
    if isinstance(v, np.ndarray) and v.dtype.kind in "iuf":  # a preset (C4, C5)
      return v.shape
    if isinstance(v, (list, tuple)):
      if depth > 2:
        raise _err(f"expected numbers or lists of numbers, got lists nested {depth + 1} deep: "
                   f"{value!r}", path, finger, fld)
      shapes = {walk(x, depth + 1) for x in v}
      if len(shapes) > 1:
        raise _err(f"expected rows of equal length, got {value!r}", path, finger, fld)
      return (len(v),) + (shapes.pop() if shapes else ())
    kind = {bool: "a boolean", str: "a string", dict: "a table"}.get(type(v), type(v).__name__)
    raise _err(f"expected numbers, got {kind} {v!r}" + (" (write numbers without quotes)"
                                                       if isinstance(v, str) else ""),
               path, finger, fld)
  walk(value, 0)


def _array(value, path, finger, fld, shape=None, ndim=None):
  _check_numbers(value, path, finger, fld)
  arr = np.asarray(value, dtype=np.float64)
  if ndim is not None and arr.ndim != ndim:
    raise _err(f"expected a {'list' if ndim == 1 else 'matrix (list of rows)'}, got {value!r}", path,
               finger, fld)
  if shape is not None and arr.shape != shape:
    raise _err(f"expected shape {shape}, got {arr.shape}", path, finger, fld)
  if not np.all(np.isfinite(arr)):
    raise _err("expected finite numbers", path, finger, fld)
  return arr


def _limits(value, path, finger, fld):
  """Force limits: a finite number or a list (one per tendon; the count is checked later)."""
  arr = _array(value, path, finger, fld)
  if arr.ndim > 1:
    raise _err(f"expected a number or a list (one per tendon), got {value!r}", path, finger, fld)
  return arr if arr.ndim else float(arr)


def _string(value, path, finger, fld):
  if not isinstance(value, str):
    raise _err(f"expected a string, got {value!r}", path, finger, fld)
  return value


def _count(table, key, default, path, finger, fld):
  v = table.get(key, default)
  if not (isinstance(v, int) and not isinstance(v, bool)) or v < 1:
    raise _err(f"'{key}' must be a whole number >= 1, got {v!r}", path, finger, fld)
  return v


def _rotation(value, path):
  r = _array(value, path, None, "frame.rotation", shape=(3, 3))
  if np.abs(r.T @ r - np.eye(3)).max() > 1e-6 or np.linalg.det(r) < 0:
    raise _err("expected a proper rotation matrix (orthonormal, det +1)", path, None,
               "frame.rotation")
  return r


def _directions(value, fmv, path, finger):
  if isinstance(value, str):
    if value != "paper":
      raise _err(f"expected \"paper\", a table {{rings, azimuths}} or a list of rows, got {value!r}",
                 path, finger, "directions")
    return presets.paper_directions(fmv), PAPER_WEIGHTS.copy()
  if isinstance(value, dict):
    unknown = set(value) - {"rings", "azimuths"}
    if unknown or "rings" not in value:
      raise _err("expected a table with 'rings' (and optional 'azimuths')", path, finger,
                 "directions")
    rings = _count(value, "rings", None, path, finger, "directions")
    azimuths = _count(value, "azimuths", 4, path, finger, "directions")
    if 1 + rings * azimuths > MAX_DIRECTIONS:
      raise _err(f"{rings} rings x {azimuths} azimuths give {1 + rings * azimuths} directions, "
                 f"more than {MAX_DIRECTIONS}", path, finger, "directions")
    d, w = hemisphere_directions(fmv, rings, azimuths)
    return d, w
  return _array(value, path, finger, "directions", ndim=2), None


def _constraints(value, n, path, finger):
  """``constraints = { A = [[...], ...], b = [...] }``: shared-actuator rows ``A f <= b``."""
  if not isinstance(value, dict) or set(value) != {"A", "b"}:
    raise _err("expected a table { A = [[...], ...], b = [...] } (rows of A f <= b, one column of A "
               "per tendon)", path, finger, "constraints")
  a = _array(value["A"], path, finger, "constraints", ndim=2)
  b = _array(value["b"], path, finger, "constraints", ndim=1)
  if a.shape[1] != n:
    raise _err(f"A has {a.shape[1]} columns but the finger has {n} tendons (one column per tendon)",
               path, finger, "constraints")
  if a.shape[0] != b.shape[0]:
    raise _err(f"A has {a.shape[0]} rows but b has {b.shape[0]} values", path, finger,
               "constraints")
  return a, b


def _check_torque_limits(lo, hi, joints, path, finger):
  """Joint torque limits, in the user's words: ``torque_min < 0 < torque_max`` at every joint (zero
  torque strictly inside the box, so the finger can hold itself; hence also min < max)."""
  for k, j in enumerate(joints):
    if not lo[k] < hi[k]:
      raise _err(f"torque_min must be < torque_max at every joint; joint {j!r} has {lo[k]:g} >= "
                 f"{hi[k]:g}", path, finger, "torque_max")
  for key, vals, ok, side in (("torque_min", lo, lo < 0, "below"), ("torque_max", hi, hi > 0,
                                                                    "above")):
    if not ok.all():
      k = int(np.argmin(ok))
      raise _err(f"must be {side} 0 N m at every joint (zero torque inside the limits: the finger "
                 f"must be able to hold itself); joint {joints[k]!r} has {vals[k]:g}", path, finger,
                 key)


def _finger(name, table, defaults, path) -> FingerEntry:
  if not isinstance(table, dict):
    raise _err("expected a table", path, name)
  merged = {**defaults, **table}
  unknown = set(merged) - FINGER_KEYS
  if unknown:
    raise _err(f"unknown key(s) {sorted(unknown)}; expected some of {sorted(FINGER_KEYS)}", path,
               name)
  for key in ("joints", "tip", "fmv"):
    if key not in merged:
      raise _err("is required", path, name, key)
  joints = merged["joints"]
  if (not isinstance(joints, list) or not joints
      or not all(isinstance(j, str) for j in joints)):
    raise _err(f"expected a non-empty list of joint names, got {joints!r}", path, name, "joints")
  tip = merged["tip"]
  if (not isinstance(tip, dict) or (("site" in tip) == ("body" in tip)) or set(tip) - TIP_KEYS
      or not isinstance(tip.get("site", tip.get("body")), str)):
    raise _err("expected { site = \"...\" } or { body = \"...\", offset = [x, y, z] }, got "
               f"{tip!r}", path, name, "tip")
  offset = _array(tip.get("offset", [0.0, 0.0, 0.0]), path, name, "tip.offset", shape=(3,))
  fmv = _array(merged["fmv"], path, name, "fmv", shape=(3,))
  norm = np.linalg.norm(fmv)
  if norm == 0:
    raise _err("must not be zero", path, name, "fmv")
  fmv = fmv / norm
  actuation = merged.get("actuation", "tendon")
  if actuation not in ("tendon", "torque"):
    raise _err(f"expected \"tendon\" or \"torque\", got {actuation!r}", path, name, "actuation")
  m = len(joints)
  coupling, torque_from = None, None
  f_min, f_max = merged.get("f_min"), merged.get("f_max")
  inputs, tendons, actuators = _mjcf_inputs(merged, path, name)
  passive = merged.get("passive")
  if passive is not None and not isinstance(passive, bool):
    raise _err(f"expected true or false, got {passive!r}", path, name, "passive")
  equalities = merged.get("equalities", True)
  if not isinstance(equalities, bool):
    raise _err(f"expected true or false, got {equalities!r}", path, name, "equalities")
  if inputs is not None:
    if actuation != "tendon":
      raise _err("MJCF inputs (coupling = \"mjcf\", tendons, actuators) are for tendon-driven "
                 "fingers; remove actuation", path, name, "actuation")
    for key in ("moment_arm", "constraints", "torque_min", "torque_max", "torque_from"):
      if key in table:
        raise _err("does not apply when the moment arms come from the MJCF", path, name, key)
  elif actuation == "tendon":
    if "coupling" not in merged:
      raise _err("is required for a tendon-driven finger (a matrix, a preset, or \"mjcf\" for "
                 "the MJCF's actuators and tendons)", path, name, "coupling")
    c = merged["coupling"]
    if isinstance(c, str):
      if c not in presets.COUPLINGS:
        raise _err(f"unknown preset {c!r}; expected one of {sorted(presets.COUPLINGS)} or a "
                   "matrix", path, name, "coupling")
      c = presets.COUPLINGS[c]
    c = _array(c, path, name, "coupling", ndim=2)
    if c.shape[0] != m:
      raise _err(f"has {c.shape[0]} rows but the finger has {m} joints (one row per joint)", path,
                 name, "coupling")
    moment_arm = merged.get("moment_arm", 1.0)
    if not _is_number(moment_arm) or not 0 < moment_arm < np.inf:
      raise _err(f"expected a positive number (metres), got {moment_arm!r}", path, name,
                 "moment_arm")
    coupling = float(moment_arm) * c
    for key, val in (("f_min", f_min), ("f_max", f_max)):
      if val is None:
        raise _err("is required for a tendon-driven finger", path, name, key)
    f_min = _limits(f_min, path, name, "f_min")
    f_max = _limits(f_max, path, name, "f_max")
  elif actuation == "torque":
    torque_from = merged.get("torque_from")
    if torque_from is not None and torque_from != "actuators":
      raise _err(f"expected \"actuators\", got {torque_from!r}", path, name, "torque_from")
    if torque_from is None:
      for key in ("torque_min", "torque_max"):
        if key not in merged:
          raise _err("is required for a torque-driven finger (or torque_from = \"actuators\")",
                     path, name, key)
      f_min = _array(merged["torque_min"], path, name, "torque_min", shape=(m,))
      f_max = _array(merged["torque_max"], path, name, "torque_max", shape=(m,))
      _check_torque_limits(f_min, f_max, joints, path, name)
    coupling = np.eye(m)
  d, w_default = _directions(merged.get("directions", "paper"), fmv, path, name)
  if "weights" in merged:
    w = _array(merged["weights"], path, name, "weights", ndim=1)
  elif w_default is not None:
    w = w_default
  else:
    raise _err("is required when directions are given as rows", path, name, "weights")
  q_min = _array(merged["q_min"], path, name, "q_min", shape=(m,)) if "q_min" in merged else None
  q_max = _array(merged["q_max"], path, name, "q_max", shape=(m,)) if "q_max" in merged else None
  constraints = (_constraints(merged["constraints"], coupling.shape[1], path, name)
                 if "constraints" in merged and coupling is not None else None)
  if inputs is not None:  # numbers; their count is checked against the MJCF's inputs
    f_min = None if f_min is None else _limits(f_min, path, name, "f_min")
    f_max = None if f_max is None else _limits(f_max, path, name, "f_max")
  return FingerEntry(
      name=name, joints=tuple(joints), tip_site=tip.get("site"), tip_body=tip.get("body"),
      tip_offset=offset, coupling=coupling, f_min=f_min, f_max=f_max, fmv=fmv, directions=d,
      weights=w, q_min=q_min, q_max=q_max, actuation=actuation, torque_from=torque_from,
      constraints=constraints, inputs=inputs, tendons=tendons, actuators=actuators,
      passive=passive, equalities=equalities)


def _names(value, path, finger, fld):
  if (not isinstance(value, list) or not value
      or not all(isinstance(v, str) and v for v in value)):
    raise _err(f"expected a non-empty list of MJCF names, got {value!r}", path, finger, fld)
  if len(set(value)) != len(value):
    raise _err("a name is listed twice", path, finger, fld)
  return tuple(value)


def _mjcf_inputs(merged, path, finger):
  """``(mode, tendons, actuators)``: ``coupling = "mjcf"`` -> ("mjcf", (), ()); ``tendons`` and/or
  ``actuators`` lists -> ("named", ...); else (None, (), ())."""
  named = [k for k in ("tendons", "actuators") if k in merged]
  if merged.get("coupling") == "mjcf":
    if named:
      raise _err(f"coupling = \"mjcf\" takes every MJCF actuator on the finger; remove {named} or "
                 "the coupling", path, finger, named[0])
    return "mjcf", (), ()
  if not named:
    return None, (), ()
  if "coupling" in merged:
    raise _err("give either a coupling matrix or the MJCF's tendons/actuators, not both", path,
               finger, "coupling")
  tendons = _names(merged["tendons"], path, finger, "tendons") if "tendons" in merged else ()
  actuators = _names(merged["actuators"], path, finger, "actuators") if "actuators" in merged else ()
  return "named", tendons, actuators


def read_spec(path) -> HandSpecFile:
  """Parse and check a hand spec file (everything that can be checked without the MJCF).

  Args:
    path: the TOML file.

  Returns:
    The parsed :class:`HandSpecFile`.

  Raises:
    FtmError: naming the file, the finger and the field, for a missing or malformed file, an
      unknown key, a missing field or a value of the wrong type or shape.
  """
  path = Path(path)
  if path.is_dir():
    raise _err("is a directory; expected a hand spec file (.toml)", path)
  if not path.is_file():
    raise _err("hand spec file not found", path)
  try:
    raw = tomllib.loads(path.read_text(encoding="utf-8"))
  except tomllib.TOMLDecodeError as e:
    raise _err(f"malformed TOML: {e}", path) from None
  except UnicodeDecodeError:
    raise _err("not a text (UTF-8) file", path) from None
  except OSError as e:
    raise _err(f"cannot read: {e.strerror or e}", path) from None
  return parse_spec(raw, path)


#: The environment variable naming the user's MuJoCo Menagerie checkout (``menagerie:`` paths).
MENAGERIE_ENV = "FTM_JAX_MENAGERIE"
#: How an ``mjcf`` value inside the Menagerie begins: ``menagerie:shadow_hand/right_hand.xml``.
MENAGERIE_PREFIX = "menagerie:"


def source_tree_menagerie() -> Path | None:
  """The source tree's stand-in for a Menagerie checkout (``tests/fixtures/menagerie``: the test
  fixtures under the Menagerie's own paths), or None where ftm_jax is installed without its tests."""
  root = Path(__file__).resolve().parents[2] / "tests" / "fixtures" / "menagerie"
  return root if root.is_dir() else None


def menagerie_root(spec_path=None) -> Path:
  """Where ``menagerie:`` paths resolve: ``$FTM_JAX_MENAGERIE`` (a checkout of
  github.com/google-deepmind/mujoco_menagerie), else the source tree's fixtures.

  Args:
    spec_path: the spec asking (errors name it).

  Returns:
    The directory.

  Raises:
    FtmError: when neither exists, saying to set the variable.
  """
  env = os.environ.get(MENAGERIE_ENV)
  if env:
    root = Path(env).expanduser()
    if not root.is_dir():
      raise _err(f"${MENAGERIE_ENV} is {env!r}, which is not a directory; set it to your "
                 "mujoco_menagerie checkout", spec_path, fld="mjcf")
    return root
  root = source_tree_menagerie()
  if root is None:
    raise _err(f"a 'menagerie:' path needs ${MENAGERIE_ENV} set to your mujoco_menagerie checkout "
               "(git clone https://github.com/google-deepmind/mujoco_menagerie)", spec_path,
               fld="mjcf")
  return root


def resolve_mjcf(text: str, spec_path) -> Path:
  """The MJCF file an ``mjcf`` value names: ``menagerie:DIR/FILE.xml`` under :func:`menagerie_root`,
  else a path relative to the spec's directory (or absolute).

  Args:
    text: the value as written.
    spec_path: the spec file.

  Returns:
    The resolved path (not checked to exist).
  """
  if text.startswith(MENAGERIE_PREFIX):
    return (menagerie_root(spec_path) / text[len(MENAGERIE_PREFIX):]).resolve()
  return (Path(spec_path).parent / text).resolve()


def parse_spec(raw: dict, path) -> HandSpecFile:
  """Check a spec already read from TOML (:func:`read_spec` without the file reading).

  Args:
    raw: the TOML document as a dict.
    path: the file it came from (errors name it; ``mjcf`` is relative to its directory).

  Returns:
    The parsed :class:`HandSpecFile`.

  Raises:
    FtmError: naming the file, the finger and the field, as :func:`read_spec`.
  """
  path = Path(path)
  if not isinstance(raw, dict):
    raise _err(f"expected a TOML document (a table), got {type(raw).__name__}", path)
  unknown = set(raw) - TOP_KEYS
  if unknown:
    raise _err(f"unknown top-level key(s) {sorted(unknown)}; expected some of {sorted(TOP_KEYS)}",
               path)
  schema = raw.get("schema", SCHEMA)
  if schema != SCHEMA or isinstance(schema, bool):
    raise _err(f"schema {schema!r} is not supported (this ftm_jax reads schema {SCHEMA})", path,
               fld="schema")
  for key in ("name", "description"):
    if key in raw:
      _string(raw[key], path, None, key)
  if "mjcf" not in raw or not isinstance(raw["mjcf"], str):
    raise _err("is required: the MJCF file, relative to the spec", path, fld="mjcf")
  try:
    mjcf = resolve_mjcf(raw["mjcf"], path)
    found = mjcf.is_file()
  except (OSError, ValueError) as e:  # a name the OS rejects (an embedded NUL, too long)
    raise _err(f"not a usable file name {raw['mjcf']!r}: {e}", path, fld="mjcf") from None
  if not found:
    what = "is a directory, not an MJCF file" if mjcf.is_dir() else "file not found"
    raise _err(f"MJCF {what}: {mjcf}", path, fld="mjcf")
  frame = raw.get("frame", {})
  if not isinstance(frame, dict) or set(frame) - {"body", "rotation", "origin"}:
    raise _err("expected a table with optional keys body, rotation, origin", path, fld="frame")
  if "body" in frame:
    _string(frame["body"], path, None, "frame.body")
  rot = _rotation(frame["rotation"], path) if "rotation" in frame else np.eye(3)
  origin = (_array(frame["origin"], path, None, "frame.origin", shape=(3,))
            if "origin" in frame else np.zeros(3))
  defaults = raw.get("defaults", {})
  if not isinstance(defaults, dict):
    raise _err("expected a table", path, fld="defaults")
  unknown = set(defaults) - FINGER_KEYS
  if unknown:  # checked here: once merged, a typo in [defaults] would be blamed on the first finger
    raise _err(f"unknown key(s) {sorted(unknown)}; expected some of {sorted(FINGER_KEYS)}", path,
               fld="defaults")
  fingers_raw = raw.get("fingers")
  if not isinstance(fingers_raw, dict) or not fingers_raw:
    raise _err("expected at least one [fingers.NAME] table", path, fld="fingers")
  fingers = {name: _finger(name, table, defaults, path) for name, table in fingers_raw.items()}
  return HandSpecFile(path=path.resolve(), name=str(raw.get("name", path.stem)), mjcf=mjcf,
                      frame_body=frame.get("body"), frame_rotation=rot, frame_origin=origin,
                      fingers=fingers, raw=raw)
