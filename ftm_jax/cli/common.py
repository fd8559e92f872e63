"""What every ``ftm-jax`` subcommand shares: the parser, argument validators, output transactions.

Every argument is checked before any JAX work starts. The checks that need nothing but the text are
argparse ``type`` s (:class:`Whole`, :class:`Real`, :class:`PathArg`, :class:`HandArg`): a bad value
stops the parser, which prints one line (:class:`Parser`). The checks that need the hand (finger
names, the voxel grid's size, a sphere's size against the fingers' reach) or several arguments at
once (the files a command will write) are functions here, called by each command right after it
loads the hand. Outputs go through :class:`ftm_jax.files.Outputs` (:func:`prepare_outputs`,
:func:`transaction`): all or nothing, never over an existing file without ``--force``.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
from pathlib import Path

import numpy as np

from ftm_jax import files
from ftm_jax.errors import FtmError

#: Exit status of a command given bad input (argparse's own status for usage errors).
EXIT_USAGE = 2
#: Exit status after Ctrl-C (128 + SIGINT, as a shell reports it).
EXIT_INTERRUPTED = 130
#: Candidates per finger must stay below this: the quasi-random sequence is exact only for indices
#: below 2^32 (:mod:`ftm_jax.maps.sampling`).
SEQUENCE_LIMIT = 1 << 32
#: Largest value of a count the compiled programs hold in an int32 (loop bounds, voxel indices).
INT32_MAX = (1 << 31) - 1
#: Largest finite float32 (the default JAX float type): lengths and targets must fit in it.
FLOAT32_MAX = float(np.finfo(np.float32).max)


class Interrupted(Exception):
  """Ctrl-C, after the command has undone its outputs; the message says what is left."""


class Parser(argparse.ArgumentParser):
  """An ArgumentParser whose usage errors are one line on stderr (``error: PROG: ...``), status 2.

  Subcommand parsers are made of the same class (argparse's ``add_subparsers`` copies it).
  """

  def error(self, message):
    """Print ``error: <prog>: <message> (see '<prog> --help')`` and exit with status 2."""
    self.exit(EXIT_USAGE, f"error: {self.prog}: {message} (see '{self.prog} --help')\n")


# --- argument types ---------------------------------------------------------------------------

class Whole:
  """argparse type: a whole number in ``[lo, hi]`` (digits, or an integral float such as ``1e6``).

  Args:
    lo: smallest value, or None (no bound).
    hi: largest value, or None.
    why: the reason for the bounds, shown in the error.
  """
  numeric = True

  def __init__(self, lo: int | None = None, hi: int | None = None, why: str = ""):
    self.lo, self.hi, self.why = lo, hi, why
    self.__name__ = "whole number"

  def describe(self) -> str:
    """The accepted range, in words."""
    what = "a positive whole number" if self.lo == 1 else "a whole number"
    parts = [] if self.lo in (None, 1) else [f">= {self.lo}"]
    parts += [] if self.hi is None else [f"up to {self.hi}"]
    return " ".join([what] + parts)

  def __call__(self, text: str) -> int:
    try:
      value = int(text)
    except ValueError:
      try:
        f = float(text)
      except ValueError:
        f = math.nan
      if not (math.isfinite(f) and f.is_integer()):
        raise argparse.ArgumentTypeError(f"expected {self.describe()}, got {text!r}") from None
      value = int(f)
    if (self.lo is not None and value < self.lo) or (self.hi is not None and value > self.hi):
      why = f" ({self.why})" if self.why else ""
      raise argparse.ArgumentTypeError(f"expected {self.describe()}{why}, got {text!r}")
    return value

  def __repr__(self):
    return f"Whole({self.lo}, {self.hi})"


class Real:
  """argparse type: a finite real number (within float32's range), optionally > 0.

  Args:
    positive: require a value > 0.
    unit: the unit, shown in the error.
  """
  numeric = True

  def __init__(self, positive: bool = False, unit: str = ""):
    self.positive, self.unit = positive, unit
    self.__name__ = "number"

  def describe(self) -> str:
    """The accepted values, in words."""
    unit = f" in {self.unit}" if self.unit else ""
    return f"{'a positive' if self.positive else 'a'} finite number{unit}"

  def __call__(self, text: str) -> float:
    try:
      value = float(text)
    except ValueError:
      raise argparse.ArgumentTypeError(f"expected {self.describe()}, got {text!r}") from None
    if not math.isfinite(value) or (self.positive and not value > 0):
      raise argparse.ArgumentTypeError(f"expected {self.describe()}, got {text!r}")
    if abs(value) > FLOAT32_MAX:
      raise argparse.ArgumentTypeError(f"expected {self.describe()} within float32's range "
                                       f"(|x| <= {FLOAT32_MAX:.3g}), got {text!r}")
    return value

  def __repr__(self):
    return f"Real(positive={self.positive})"


class PathArg:
  """argparse type: a path, checked for what the command does with it.

  Kinds: ``"file"`` (an existing file, read), ``"dir"`` (an existing directory, read),
  ``"file_or_dir"`` (either, read), ``"out_dir"`` (a directory to write in: if it exists it is a
  directory, and files can be created where it is or will be), ``"out_file"`` (a file to write:
  not a directory, and its directory can be written).

  Args:
    kind: one of the kinds above.
    what: what is expected, for the error (``"a map file (.npz)"``).
  """
  KINDS = ("file", "dir", "file_or_dir", "out_dir", "out_file")

  def __init__(self, kind: str, what: str):
    if kind not in self.KINDS:
      raise ValueError(f"kind must be one of {self.KINDS}, got {kind!r}")
    self.kind, self.what = kind, what
    self.__name__ = "path"

  def __call__(self, text: str) -> Path:
    problem = path_problem(text, self.kind, self.what)
    if problem:
      raise argparse.ArgumentTypeError(problem)
    return Path(text)

  def __repr__(self):
    return f"PathArg({self.kind!r})"


def path_problem(text, kind: str, what: str) -> str | None:
  """Why ``text`` cannot serve as a path of ``kind`` (see :class:`PathArg`), or None.

  Args:
    text: the path as given.
    kind: a :class:`PathArg` kind.
    what: what is expected, for the message.

  Returns:
    None, or a message naming the path.
  """
  if not str(text):
    return f"an empty path; expected {what}"
  try:
    p = Path(text)
    exists, is_dir = p.exists(), p.is_dir()
  except (OSError, ValueError) as e:  # an embedded NUL, a name too long
    return f"{text!r} is not a usable path ({e}); expected {what}"
  if kind in ("file", "dir", "file_or_dir"):
    if not exists:
      return f"{p}: not found; expected {what}"
    if kind == "file" and is_dir:
      return f"{p}: is a directory; expected {what}"
    if kind == "dir" and not is_dir:
      return f"{p}: is a file; expected {what}"
    if not os.access(p, os.R_OK):
      return f"{p}: cannot be read; expected {what}"
    return None
  if kind == "out_file":
    if is_dir:
      return f"{p}: is a directory; expected {what}"
    problem = files.writable_dir_problem(p.parent)
  else:
    problem = files.writable_dir_problem(p)
  return None if problem is None else f"cannot write {p}: {problem}"


class HandArg:
  """argparse type: a bundled hand's name or an existing hand spec file (checked as
  :func:`ftm_jax.hand.model.load_hand` would look it up: the bundled names first)."""

  def __init__(self):
    self.__name__ = "hand"

  def __call__(self, text: str) -> str:
    from ftm_jax.hand.model import BUNDLED, hand_not_found
    if text in BUNDLED:
      return text
    problem = path_problem(text, "file", "a hand spec file (.toml)")
    if problem is None:
      return text
    if not Path(text).exists():
      raise argparse.ArgumentTypeError(f"{text}: {hand_not_found(text)}")
    raise argparse.ArgumentTypeError(problem)

  def __repr__(self):
    return "HandArg()"


#: The counts the commands take, with their bounds and the reasons.
CANDIDATES = Whole(1, SEQUENCE_LIMIT - 1, "the quasi-random sequence is exact only below 2^32")
CHUNK = Whole(1, INT32_MAX, "a chunk's offsets are int32")
STEPS = Whole(0, INT32_MAX, "the compiled loop counts in int32")
POSITIVE_STEPS = Whole(1, INT32_MAX, "the compiled loop counts in int32")
REFINE = Whole(0, INT32_MAX - 1, "the compiled loop counts K + 1 visits in int32")
SEED = Whole()
LENGTH = Real(positive=True, unit="metres")
COORDINATE = Real(unit="metres")


# --- checks needing the hand or several arguments -----------------------------------------------

def finger_list(arg) -> list[str] | None:
  """``"a,b"`` -> ``["a", "b"]``; None or an empty list -> None (every finger).

  Args:
    arg: the comma-separated names, or None.

  Returns:
    The names, or None.
  """
  if arg is None:
    return None
  names = [s.strip() for s in arg.split(",") if s.strip()]
  return names or None


def check_fingers(hand, names, flag: str) -> list[str]:
  """The named fingers of ``hand``, each once, each usable as a file name.

  Args:
    hand: the hand.
    names: finger names.
    flag: the option they came from (for the error).

  Returns:
    ``names`` as a list.

  Raises:
    FtmError: an unknown finger, a finger named twice.
  """
  names = list(names)
  for n in names:
    if n not in hand.fingers:
      raise FtmError(f"unknown finger {n!r}; hand '{hand.name}' has {list(hand.fingers)}",
                     field=flag)
  twice = sorted({n for n in names if names.count(n) > 1})
  if twice:
    raise FtmError(f"finger(s) {twice} named more than once", field=flag)
  for n in names:
    file_stem(n, flag)
  return names


def file_stem(name: str, flag: str) -> str:
  """``name`` if it can be a file name in the output directory (no ``/``, not ``.`` or ``..``).

  Args:
    name: a finger name that will name a file.
    flag: the option or field it came from (for the error).

  Returns:
    ``name``.

  Raises:
    FtmError: if it cannot.
  """
  if not name or name in (".", "..") or any(c in name for c in "/\\\0"):
    raise FtmError(f"finger name {name!r} cannot name a file (it would write outside the output "
                   "directory)", field=flag)
  return name


def physical_memory() -> int | None:
  """This machine's memory in bytes, or None where the OS does not say."""
  try:
    return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
  except (AttributeError, ValueError, OSError):
    return None


def reach(hand, name: str) -> tuple[np.ndarray, float]:
  """A ball, in the hand frame, that holds the finger's fingertip at every configuration.

  Its centre is the first joint's anchor (fixed: the joints before it are not the finger's). The
  distance between consecutive joint anchors, and from the last anchor to the fingertip, does not
  change when a hinge turns (each turns everything after it about an axis through its anchor), so
  the tip is within their sum of the centre; a slide joint adds at most its travel from ``qpos0``.
  Computed with MuJoCo's C API at ``qpos0``: no JAX.

  Args:
    hand: the hand.
    name: the finger.

  Returns:
    ``(centre (3,), radius)`` in metres.
  """
  import mujoco
  m = hand.mj_model
  d = mujoco.MjData(m)
  d.qpos[:] = hand.qpos0
  mujoco.mj_kinematics(m, d)
  f = hand.finger(name)
  jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in f.joint_names]
  tip = d.xpos[f.tip_body] + d.xmat[f.tip_body].reshape(3, 3) @ f.tip_offset
  pts = np.asarray([d.xanchor[j] for j in jids] + [tip], np.float64)
  radius = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
  q0 = np.asarray(hand.qpos0)[f.qpos_adr]
  for k, j in enumerate(jids):
    if int(m.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_SLIDE):
      radius += float(max(abs(f.q_min[k] - q0[k]), abs(f.q_max[k] - q0[k])))
  centre = (pts[0] - np.asarray(hand.frame_origin)) @ np.asarray(hand.frame_rotation)
  return centre, radius


def check_voxel_size(hand, names, voxel_size: float, flag: str = "--voxel-size") -> None:
  """The grid a map of each finger would get at this voxel size is neither degenerate nor too big.

  The map builder sizes a finger's grid from its fingertip's bounding box (plus a margin,
  :func:`ftm_jax.maps.grid.make_grid`), which lies within the :func:`reach` ball: so the grid of
  that ball bounds it. That bound must stay below 2^31 voxels (voxel indices are int32) and its
  arrays (:class:`~ftm_jax.maps.FtmMap`: at least one bool, the configuration, five metrics, the
  peak force per direction and a count per voxel, float32) must fit in this machine's memory; and a
  voxel may not be wider than the whole workspace.

  Args:
    hand: the hand.
    names: the fingers to map.
    voxel_size: the voxel edge (m), positive and finite.
    flag: the option it came from.

  Raises:
    FtmError: naming the option, the finger and the bound.
  """
  from ftm_jax.maps.grid import make_grid
  memory = physical_memory()
  for n in names:
    centre, radius = reach(hand, n)
    if voxel_size > 2 * radius:
      raise FtmError(f"{voxel_size:g} m is wider than the whole workspace of finger {n!r} (its tip "
                     f"stays within {2 * radius:.3g} m across): the map would be one voxel",
                     field=flag)
    per_axis = 2 * radius / voxel_size
    if per_axis ** 3 > 1e15:  # far beyond either bound; make_grid's integers would overflow
      voxels = per_axis ** 3
    else:
      voxels = make_grid(centre - radius, centre + radius, voxel_size).size
    f = hand.finger(n)
    per_voxel = 1 + 4 * (f.num_joints + 5 + len(f.spec.weights) + 1)
    tip = (f"the tip of finger {n!r} stays within {radius:.3g} m of its first joint, so its grid "
           f"may hold up to {voxels:.3g} voxels")
    if voxels > INT32_MAX:
      raise FtmError(f"{voxel_size:g} m is too small: {tip}, more than the {INT32_MAX} that int32 "
                     "voxel indices address; choose a larger voxel size", field=flag)
    if memory is not None and voxels * per_voxel > memory:
      raise FtmError(f"{voxel_size:g} m is too small: {tip}, whose arrays ({per_voxel} bytes each) "
                     f"would need {voxels * per_voxel / 2**30:.3g} GiB, more than this machine's "
                     f"{memory / 2**30:.3g} GiB; choose a larger voxel size", field=flag)


def check_chunk(hand, names, candidates: int | None, chunk: int | None, method: str,
                default: int) -> None:
  """``--chunk-size`` against what the build can hold.

  A chunk's offset is an int32 inside the compiled loop; every candidate of a chunk holds at least
  its configuration, fingertip, Jacobian and mass matrix (float32) for every finger at once, which
  must fit in this machine's memory; and the sample method evaluates whole chunks,
  ``ceil(candidates / chunk) * chunk`` indices of the quasi-random sequence, which must stay in its
  exact range (below 2^32).

  Args:
    hand: the hand.
    names: the fingers built together.
    candidates: ``--candidates`` (None: ``default``).
    chunk: ``--chunk-size`` (None: the builder's default for the device: nothing to check).
    method: ``"sample"`` or ``"ik"``.
    default: the default candidate count of the sample method.

  Raises:
    FtmError: naming ``--chunk-size``.
  """
  if chunk is None:
    return
  if chunk > INT32_MAX:
    raise FtmError(f"{chunk} is more than the {INT32_MAX} candidates a chunk's int32 offsets "
                   "count", field="--chunk-size")
  per = sum(4 * (m + 3 + 3 * m + m * m) for m in (hand.finger(n).num_joints for n in names))
  memory = physical_memory()
  if memory is not None and chunk * per > memory:
    raise FtmError(f"{chunk} candidates per chunk need at least {chunk * per / 2**30:.3g} GiB "
                   f"({per} bytes each: configurations, fingertips, Jacobians and mass matrices of "
                   f"{len(names)} finger(s)), more than this machine's {memory / 2**30:.3g} GiB",
                   field="--chunk-size")
  if method == "sample":
    n = candidates or default
    evaluated = -(-n // chunk) * chunk
    if evaluated > SEQUENCE_LIMIT:
      raise FtmError(f"{chunk} candidates per chunk round {n} candidates up to {evaluated}, beyond "
                     "the 2^32 points of the quasi-random sequence that are exact; choose a chunk "
                     "that divides the candidates or a smaller one", field="--chunk-size")


def seed_key(seed: int):
  """A JAX PRNG key for any integer seed.

  Seeds from 0 to 2^32 - 1 give ``jax.random.key(seed)``. ``jax.random.key`` alone takes only
  64-bit seeds and, with 32-bit types, keeps their low 32 bits (so 2^32 and 0 would give one key);
  any other seed starts from its low 32 bits and folds in its sign and its higher 32-bit words, so
  that distinct seeds give distinct keys.

  Args:
    seed: any Python int.

  Returns:
    The key.
  """
  import jax
  low = seed % SEQUENCE_LIMIT
  key = jax.random.key(low)
  if 0 <= seed < SEQUENCE_LIMIT:
    return key
  high = seed // SEQUENCE_LIMIT  # nonzero: seeds differing only in it differ here
  words = []
  mag = abs(high)
  while mag:
    words.append(mag % SEQUENCE_LIMIT)
    mag //= SEQUENCE_LIMIT
  for w in [1 if high > 0 else 2, len(words)] + words:
    key = jax.random.fold_in(key, w)
  return key


# --- outputs --------------------------------------------------------------------------------------

def prepare_outputs(directory, names, force: bool, flag: str = "--out") -> files.Outputs:
  """Check, before any work, that a command's outputs can be written, and return their transaction.

  Args:
    directory: where the outputs go.
    names: the files, relative to ``directory``.
    force: whether existing files may be replaced.
    flag: the option that named the directory.

  Returns:
    A :class:`ftm_jax.files.Outputs` to use with :func:`transaction`.

  Raises:
    FtmError: the directory is a file or cannot be written, or (without ``force``) an output exists;
      naming every existing file.
  """
  problem = files.writable_dir_problem(directory)
  if problem:
    raise FtmError(f"cannot write {directory}: {problem}", field=flag)
  outputs = files.Outputs(directory, names, overwrite=force)
  existing = outputs.existing()
  if existing and not force:
    raise FtmError(f"would overwrite {[str(p) for p in existing]}; pass --force to replace them, "
                   f"or choose another {flag}", source=directory)
  return outputs


@contextlib.contextmanager
def transaction(outputs: files.Outputs):
  """Run a command's work and writes as one transaction over ``outputs``.

  On Ctrl-C anywhere inside (the computation or the writes) every output is undone and
  :class:`Interrupted` is raised saying nothing was written; a write that fails becomes an
  FtmError naming the file (nothing written either).

  Args:
    outputs: from :func:`prepare_outputs`.

  Yields:
    ``outputs`` (write each file to ``outputs.stage(name)``).
  """
  try:
    with outputs:
      yield outputs
  except KeyboardInterrupt:
    raise Interrupted(f"nothing written to {outputs.directory}") from None
  except FileExistsError as e:
    raise FtmError(f"appeared while the command ran; not replaced (pass --force to replace it); "
                   f"nothing written to {outputs.directory}", source=e.filename) from None
  except OSError as e:
    raise FtmError(f"cannot write: {e.strerror or e}; nothing written to {outputs.directory}",
                   source=e.filename or outputs.directory) from None


def warn(message: str) -> None:
  """One ``warning:`` line on stderr."""
  print(f"warning: {message}", file=sys.stderr, flush=True)


def hand_for(ftm_map, source, override=None):
  """The hand a saved map was made from: ``override`` (a spec path or bundled name) if given, else
  the map's ``hand_source`` if that file exists, else its bundled hand by name.

  Raises:
    FtmError: if none of these can be found, saying to pass ``--hand SPEC``.
  """
  from ftm_jax.hand.model import BUNDLED, load_hand
  if override:
    return load_hand(override)
  meta = ftm_map.metadata or {}
  path = meta.get("hand_source")
  if path and Path(path).is_file():
    return load_hand(Path(path))
  name = meta.get("hand")
  if name in BUNDLED:
    return load_hand(name)
  raise FtmError(f"cannot find the hand the map was made from (hand_source {path!r} does not "
                 f"exist, hand {name!r} is not bundled); pass --hand SPEC", source=source,
                 field="hand_source")
