"""FtmMap: a finger's voxelized assessment (paper Sec. III-E, Fig. 1), its file format and queries.

Voxel ``(i, j, k)`` is the cube of side ``voxel_size`` centred at ``origin + voxel_size * (i, j, k)`` in
the hand frame. Unreachable voxels (no candidate configuration put the fingertip there) have
``reachable == False`` and every metric 0, ``q`` 0: masked, never NaN.

File format: one ``.npz`` holding the arrays and a ``metadata`` entry, a JSON string with
``schema`` (:data:`SCHEMA`), units, the grid, and the hand spec the map was made from.
"""

from __future__ import annotations

import html
import json
import struct
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from ftm_jax import files
from ftm_jax.errors import FtmError
from ftm_jax.maps import coverage
from ftm_jax.maps import pose as pose_mod
from ftm_jax.maps.grid import Grid, trilinear
from ftm_jax.metrics.force import MODELS

SCHEMA = 1
ARRAYS = ("reachable", "q", "fi", "dmi", "jli", "ftm", "radius", "peak_forces", "counts")
QUERY_FIELDS = ("ftm", "fi", "dmi", "jli", "radius")
UNITS = {"position": "m", "fi": "N", "peak_forces": "N", "ftm": "N", "dmi": "1", "jli": "1",
         "radius": "m/s^2", "q": "rad (or m for slide joints)", "voxel_size": "m"}


@dataclass(frozen=True, eq=False)
class FtmMap:
  """One finger's assessment map.

  Attributes:
    finger: finger name.
    joint_names: the finger's joints, the order of ``q``'s last axis.
    grid: the :class:`~ftm_jax.maps.grid.Grid` (origin, voxel size, shape) in the hand frame.
    reachable: (nx, ny, nz) bool.
    q: (nx, ny, nz, m) best configuration per voxel.
    fi: (nx, ny, nz) Force Index of that configuration (N), eq. 17.
    dmi: (nx, ny, nz) normalised DMI ``R / r_max``, eq. 20.
    jli: (nx, ny, nz) Joint Limits Index, eq. 23.
    ftm: (nx, ny, nz) Fingertip Manipulability (N), eq. 24.
    radius: (nx, ny, nz) ``R(P_acc)`` (m/s^2).
    peak_forces: (nx, ny, nz, r) peak force along each direction (N).
    counts: (nx, ny, nz) candidate configurations whose tip fell in the voxel.
    r_max: the R_max of eq. 20 (largest R over all candidates of the finger).
    directions: (r, 3) the direction set, hand frame.
    weights: (r,) its weights.
    metadata: method, candidates, key, dtype, hand name and spec text, units, timings.
  """
  finger: str
  joint_names: tuple[str, ...]
  grid: Grid
  reachable: np.ndarray
  q: np.ndarray
  fi: np.ndarray
  dmi: np.ndarray
  jli: np.ndarray
  ftm: np.ndarray
  radius: np.ndarray
  peak_forces: np.ndarray
  counts: np.ndarray
  r_max: float
  directions: np.ndarray
  weights: np.ndarray
  metadata: dict = field(default_factory=dict)

  @property
  def origin(self) -> np.ndarray:
    """(3,) centre of voxel (0, 0, 0), hand frame (m)."""
    return np.asarray(self.grid.origin)

  @property
  def voxel_size(self) -> float:
    return float(self.grid.voxel_size)

  @property
  def shape(self) -> tuple[int, int, int]:
    return tuple(int(s) for s in self.reachable.shape)

  @property
  def num_reachable(self) -> int:
    return int(np.count_nonzero(self.reachable))

  def centers(self) -> np.ndarray:
    """(nx, ny, nz, 3) voxel centres in the hand frame."""
    return self.grid.centers()

  def voxel_of(self, points) -> tuple[np.ndarray, np.ndarray]:
    """Integer voxel indices (..., 3) of points (..., 3) and whether each lies inside the grid."""
    return self.grid.index_of(points)

  def stored_q(self, point) -> np.ndarray:
    """The stored configuration of the voxel containing ``point`` (3,), or of the nearest reachable
    voxel when that one is unreachable or off the grid.

    Raises:
      FtmError: if the map has no reachable voxel.
    """
    idx, inside = self.voxel_of(point)
    if inside and self.reachable[tuple(idx)]:
      return np.asarray(self.q[tuple(idx)], np.float64)
    if not self.reachable.any():
      raise FtmError("the map has no reachable voxel", finger=self.finger, field="reachable")
    centres = self.centers()[self.reachable]
    k = int(np.argmin(np.linalg.norm(centres - np.asarray(point), axis=1)))
    return np.asarray(self.q[self.reachable][k], np.float64)

  @property
  def warnings(self) -> list[str]:
    """What the map's coverage statistics warn of (``metadata["coverage"]``,
    :mod:`ftm_jax.maps.coverage`); empty when its candidates cover the workspace well."""
    return coverage.warnings((self.metadata or {}).get("coverage"))

  def summary(self) -> dict:
    """Ranges of the metrics over reachable voxels, and the coverage (the CLI's table row)."""
    r = self.reachable
    rng = lambda a: (float(a[r].min()), float(a[r].max())) if r.any() else (0.0, 0.0)
    cov = (self.metadata or {}).get("coverage") or {}
    return {"finger": self.finger, "voxels": self.num_reachable,
            "candidates": int(self.metadata.get("candidates", int(self.counts.sum()))),
            "fi": rng(self.fi), "dmi": rng(self.dmi), "jli": rng(self.jli), "ftm": rng(self.ftm),
            "seconds": float(self.metadata.get("seconds", float("nan"))),
            "candidates_per_voxel": (cov.get("candidates_per_voxel") or {}).get("median"),
            "missed_voxels": cov.get("missed_voxels"), "warnings": self.warnings}

  def __repr__(self):
    return (f"FtmMap({self.finger!r}, {self.num_reachable} reachable voxels of "
            f"{self.voxel_size * 1000:g} mm, grid {self.shape})")

  def _repr_html_(self) -> str:
    """The notebook display: a summary table (grid, reachable volume, metric ranges, provenance).
    The 3D view is ``ftm_jax.view(m)`` (the maps layer draws nothing itself)."""
    esc = lambda x: html.escape(str(x))
    s = self.summary()
    meta = self.metadata or {}
    r = self.reachable
    mean = lambda a: float(np.asarray(a, np.float64)[r].mean()) if r.any() else 0.0
    volume = self.num_reachable * self.voxel_size ** 3 * 1e6
    rows = [("finger", esc(self.finger)), ("joints", esc(", ".join(self.joint_names))),
            ("grid", f"{' x '.join(str(n) for n in self.shape)} voxels of "
                     f"{self.voxel_size * 1000:g} mm, origin ("
                     + ", ".join(f"{x * 1000:.1f}" for x in self.origin) + ") mm"),
            ("reachable", f"{self.num_reachable:,} voxels ({volume:.3g} cm&sup3;)")]
    for key, label, unit in (("fi", "FI", "N"), ("dmi", "DMI", ""), ("jli", "JLI", ""),
                             ("ftm", "FtM", "N")):
      lo, hi = s[key]
      avg = mean(getattr(self, key))
      rows.append((label, f"{lo:.4g} &ndash; {hi:.4g} {unit} (mean {avg:.4g})"))
    rows.append(("R<sub>max</sub>", f"{self.r_max:.4g} m/s&sup2;"))
    rows.append(("made by", esc(f"{meta.get('method', '?')}, {meta.get('candidates', '?')} "
                                f"candidates, {meta.get('dtype', '?')}, hand "
                                f"{meta.get('hand', '?')}")))
    body = "".join(f"<tr><th style=\"text-align:left\">{k}</th><td style=\"text-align:left\">"
                   f"{v}</td></tr>" for k, v in rows)
    return (f"<table><caption style=\"text-align:left\"><b>FtmMap</b> &middot; "
            f"<code>ftm_jax.view(m)</code> draws it in 3D</caption>{body}</table>")

  # --- queries -------------------------------------------------------------------------------

  def query(self, points, field: str = "ftm", *, outside: float = 0.0):
    """Trilinear interpolation of a field at arbitrary points, differentiable in the points.

    Unreachable voxels count as ``outside`` (default 0) in the interpolation, so the value falls off
    smoothly to ``outside`` across the last voxel at the workspace boundary; points beyond the grid
    get ``outside``. Works inside ``jax.jit``/``jax.grad`` (the map's arrays are constants).

    Args:
      points: (..., 3) points in the hand frame (m).
      field: one of ``ftm, fi, dmi, jli, radius``.
      outside: value of unreachable voxels and points off the grid.

    Returns:
      (...) interpolated values.
    """
    if field not in QUERY_FIELDS:
      raise ValueError(f"field must be one of {QUERY_FIELDS}, got {field!r}")
    values = jnp.where(jnp.asarray(self.reachable), jnp.asarray(getattr(self, field)), outside)
    return trilinear(values, jnp.asarray(self.origin, values.dtype), self.voxel_size, points,
                     outside)

  def reach(self, points):
    """Trilinear interpolation of the reachable mask (1 inside, 0 outside), for penalties."""
    values = jnp.asarray(self.reachable, dtype=jnp.result_type(float))
    return trilinear(values, jnp.asarray(self.origin, values.dtype), self.voxel_size, points, 0.0)

  def best_pose(self, hand, targets, **kwargs):
    """The stored best pose for fingertip targets (T, 3), refined by IK onto them, with its metrics;
    see :func:`ftm_jax.maps.pose.best_pose` (keyword arguments are passed on)."""
    return pose_mod.best_pose(self, hand, targets, **kwargs)

  # --- files ---------------------------------------------------------------------------------

  def save(self, path, *, overwrite: bool = False) -> Path:
    """Write the map to ``path`` (``.npz``). Refuses to overwrite an existing file unless asked.

    The file appears whole or not at all (:func:`ftm_jax.files.atomic_open`): an interrupted or
    failed save leaves no partial file and an existing one untouched.

    Args:
      path: the file; ``.npz`` is appended when it has another suffix or none.
      overwrite: replace an existing file.

    Returns:
      The path written.

    Raises:
      FtmError: the file exists (and not ``overwrite``), a value is not finite, or it cannot be
        written (naming the file).
    """
    path = npz_path(path)
    if path.exists() and not overwrite:
      raise FtmError("file exists; pass overwrite=True (CLI: --force) to replace it", source=path)
    for name in ARRAYS:
      if not np.all(np.isfinite(np.asarray(getattr(self, name), dtype=np.float64))):
        raise FtmError(f"refusing to save non-finite values in '{name}'", source=path, field=name)
    meta = dict(self.metadata)
    meta.update(schema=SCHEMA, finger=self.finger, joint_names=list(self.joint_names),
                origin=[float(x) for x in self.origin], voxel_size=float(self.voxel_size),
                shape=list(self.shape), r_max=float(self.r_max), units=UNITS)
    arrays = {name: np.asarray(getattr(self, name)) for name in ARRAYS}
    arrays["directions"] = np.asarray(self.directions)
    arrays["weights"] = np.asarray(self.weights)
    try:
      path.parent.mkdir(parents=True, exist_ok=True)
      with files.atomic_open(path, "wb", overwrite=overwrite) as fh:
        np.savez_compressed(fh, metadata=np.asarray(json.dumps(meta)), **arrays)
    except FileExistsError:
      raise FtmError("file exists; pass overwrite=True (CLI: --force) to replace it",
                     source=path) from None
    except OSError as e:
      raise FtmError(f"cannot write the map: {e.strerror or e}", source=path) from None
    return path


def npz_path(path) -> Path:
  """The file :meth:`FtmMap.save` writes for ``path``: ``path`` itself if it ends in ``.npz``, else
  ``path`` with ``.npz`` appended.

  Args:
    path: a file name.

  Returns:
    The ``.npz`` path.
  """
  path = Path(path)
  return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")


#: The first bytes of every zip archive (an .npz is one) that holds at least one member.
ZIP_MAGIC = b"PK\x03\x04"
#: Errors that reading a damaged zip / npy stream raises, in zipfile, zlib and numpy's npy reader.
_READ_ERRORS = (zipfile.BadZipFile, zlib.error, OSError, ValueError, EOFError, KeyError,
                struct.error, UnicodeDecodeError, NotImplementedError, OverflowError, MemoryError)
#: Metadata fields of a map and the types they must have (those the loader or its users read).
_META_TYPES = {"finger": str, "joint_names": list, "origin": list, "voxel_size": (int, float),
               "shape": list, "r_max": (int, float)}
_META_OPTIONAL = {"hand": str, "hand_source": str, "hand_spec": str, "method": str, "model": str,
                  "gravity": bool, "candidates": int, "evaluated": int, "dtype": str,
                  "seconds": (int, float), "compile_seconds": (int, float),
                  "run_seconds": (int, float)}


def _bad(path, what, fld=None):
  return FtmError(what, source=path, field=fld)


def _check_meta(meta, path) -> None:
  """The metadata's types and values, so that nothing built from them fails later."""
  if not isinstance(meta, dict):
    raise _bad(path, f"damaged metadata: expected a JSON object, got {type(meta).__name__}",
               "metadata")
  schema = meta.get("schema")
  if schema != SCHEMA or isinstance(schema, bool):
    raise _bad(path, f"map schema {schema!r} is not supported (this ftm_jax reads schema {SCHEMA})",
               "schema")
  for key, types in list(_META_TYPES.items()) + list(_META_OPTIONAL.items()):
    if key not in meta:
      if key in _META_TYPES:
        raise _bad(path, "damaged metadata: missing", key)
      continue
    v = meta[key]
    wrong = not isinstance(v, types) or (isinstance(v, bool) and types is not bool)
    if wrong:
      raise _bad(path, f"damaged metadata: expected {getattr(types, '__name__', 'a number')}, got "
                 f"{v!r}", key)
  names = meta["joint_names"]
  if not names or not all(isinstance(n, str) for n in names):
    raise _bad(path, f"damaged metadata: expected joint names, got {names!r}", "joint_names")
  num = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)
  if len(meta["origin"]) != 3 or not all(num(x) and np.isfinite(x) for x in meta["origin"]):
    raise _bad(path, f"damaged metadata: expected 3 finite numbers, got {meta['origin']!r}",
               "origin")
  if not 0 < meta["voxel_size"] < np.inf:
    raise _bad(path, f"damaged metadata: expected a positive voxel size, got "
               f"{meta['voxel_size']!r}", "voxel_size")
  shape = meta["shape"]
  if (len(shape) != 3 or not all(isinstance(n, int) and not isinstance(n, bool) and n > 0
                                 for n in shape)):
    raise _bad(path, f"damaged metadata: expected 3 positive whole numbers, got {shape!r}", "shape")
  if not 0 <= meta["r_max"] < np.inf:
    raise _bad(path, f"damaged metadata: expected a finite R_max >= 0, got {meta['r_max']!r}",
               "r_max")
  if meta.get("model", MODELS[0]) not in MODELS:
    raise _bad(path, f"damaged metadata: expected one of {MODELS}, got {meta['model']!r}", "model")


def _check_arrays(data, meta, path) -> None:
  """Every array present, of the grid's shape, of a numeric (or bool) dtype, finite."""
  missing = [k for k in ARRAYS + ("directions", "weights") if k not in data]
  if missing:
    raise _bad(path, f"missing arrays {missing}", missing[0])
  shape = tuple(meta["shape"])
  weights, directions = data["weights"], data["directions"]
  if weights.ndim != 1 or weights.shape[0] < 1:
    raise _bad(path, f"expected one weight per direction, got an array of shape {weights.shape}",
               "weights")
  r, m = weights.shape[0], len(meta["joint_names"])
  want = {k: shape for k in ARRAYS}
  want.update(q=shape + (m,), peak_forces=shape + (r,), directions=(r, 3), weights=(r,))
  for k in ("weights", "directions") + ARRAYS:
    a = data[k]
    if a.shape[:3] != shape and k in ARRAYS:
      raise _bad(path, f"array shape {a.shape} does not match the grid {shape}", k)
    if a.shape != want[k]:
      raise _bad(path, f"array shape {a.shape}, expected {want[k]}", k)
    kind = "b" if k == "reachable" else ("iu" if k == "counts" else "fiu")
    if a.dtype.kind not in kind:
      raise _bad(path, f"array of type {a.dtype}, expected "
                 f"{'bool' if k == 'reachable' else 'integers' if k == 'counts' else 'numbers'}", k)
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
      raise _bad(path, "array holds non-finite values", k)


def load_map(path) -> FtmMap:
  """Read a map written by :meth:`FtmMap.save`.

  Everything is checked before a map is returned: the file is an .npz archive, its metadata a JSON
  object of the known fields and types, and every array is present with the grid's shape, a numeric
  dtype and finite values. Anything else is an error.

  Args:
    path: the ``.npz`` file.

  Returns:
    The :class:`FtmMap`.

  Raises:
    FtmError: for a missing file, a directory, a file that is not an ftm_jax map, a damaged file, a
      file of another schema, or missing/inconsistent arrays, naming the file and the field.
  """
  path = Path(path)
  if path.is_dir():
    raise FtmError("is a directory; expected a map file (.npz)", source=path)
  if not path.is_file():
    raise FtmError("map file not found", source=path)
  try:
    with open(path, "rb") as fh:
      head = fh.read(len(ZIP_MAGIC))
  except OSError as e:
    raise FtmError(f"cannot read: {e.strerror or e}", source=path) from None
  if head != ZIP_MAGIC:
    raise FtmError("not an ftm_jax map (.npz) file" + (": the file is empty" if not head else ""),
                   source=path)
  try:
    with np.load(path, allow_pickle=False) as z:
      if not hasattr(z, "files"):
        raise FtmError("not an ftm_jax map (.npz) file", source=path)
      data = {}
      for k in z.files:
        try:
          data[k] = z[k]
        except ValueError as e:
          if "allow_pickle" in str(e):  # numpy's hint; an ftm_jax map never holds objects
            raise FtmError(f"not an ftm_jax map: member {k!r} holds Python objects", source=path,
                           field=k) from None
          raise
  except FtmError:
    raise
  except _READ_ERRORS as e:
    raise FtmError(f"damaged ftm_jax map (.npz) file: {e}", source=path) from None
  if "metadata" not in data:
    raise FtmError("not an ftm_jax map: no metadata", source=path, field="metadata")
  md = data["metadata"]
  if md.dtype.kind != "U" or md.shape != ():
    raise FtmError(f"damaged metadata: expected a JSON string, got an array of {md.dtype} "
                   f"{md.shape}", source=path, field="metadata")
  try:
    meta = json.loads(str(md))
  except (json.JSONDecodeError, RecursionError) as e:
    raise FtmError(f"damaged metadata: {e}", source=path, field="metadata") from None
  _check_meta(meta, path)
  _check_arrays(data, meta, path)
  shape = tuple(meta["shape"])
  # voxel_size stays: build_map records it in the metadata too (a round trip keeps the metadata)
  meta_out = {k: v for k, v in meta.items()
              if k not in ("schema", "finger", "joint_names", "origin", "shape", "r_max")}
  grid = Grid(origin=np.asarray(meta["origin"], np.float64),
              voxel_size=float(meta["voxel_size"]), shape=shape)
  return FtmMap(finger=meta["finger"], joint_names=tuple(meta["joint_names"]), grid=grid,
                r_max=float(meta["r_max"]), directions=data["directions"],
                weights=data["weights"], metadata=meta_out,
                **{k: data[k] for k in ARRAYS})


def save_maps(maps: dict, directory, *, overwrite: bool = False) -> list[Path]:
  """Save several maps as ``directory/<finger>.npz``.

  Args:
    maps: finger name -> map.
    directory: the directory (created if needed).
    overwrite: replace existing files.

  Returns:
    The paths written.
  """
  return [m.save(Path(directory) / f"{name}.npz", overwrite=overwrite) for name, m in maps.items()]


def load_maps(directory) -> dict:
  """Load every ``*.npz`` map in a directory, by finger name.

  Args:
    directory: the directory.

  Returns:
    finger name -> :class:`FtmMap`.

  Raises:
    FtmError: the directory is missing or holds no map, a file is not a map, or two files hold maps
      of the same finger.
  """
  directory = Path(directory)
  if not directory.exists():
    raise FtmError("directory of maps not found", source=directory)
  if not directory.is_dir():
    raise FtmError("is a file; expected a directory of maps (.npz)", source=directory)
  paths = sorted(p for p in directory.glob("*.npz"))
  if not paths:
    raise FtmError("no .npz maps in directory", source=directory)
  maps, where = {}, {}
  for p in paths:
    m = load_map(p)
    if m.finger in maps:
      raise FtmError(f"two maps of finger {m.finger!r}: {where[m.finger].name} and {p.name}; keep "
                     "one per finger", source=directory, finger=m.finger)
    maps[m.finger], where[m.finger] = m, p
  return maps
