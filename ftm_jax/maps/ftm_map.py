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
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from ftm_jax.errors import FtmError
from ftm_jax.maps import pose as pose_mod
from ftm_jax.maps.grid import Grid, trilinear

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

  def summary(self) -> dict:
    """Ranges of the metrics over reachable voxels (the CLI's table row)."""
    r = self.reachable
    rng = lambda a: (float(a[r].min()), float(a[r].max())) if r.any() else (0.0, 0.0)
    return {"finger": self.finger, "voxels": self.num_reachable,
            "candidates": int(self.metadata.get("candidates", int(self.counts.sum()))),
            "fi": rng(self.fi), "dmi": rng(self.dmi), "jli": rng(self.jli), "ftm": rng(self.ftm),
            "seconds": float(self.metadata.get("seconds", float("nan")))}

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

    Returns:
      The path written.
    """
    path = Path(path)
    if path.suffix != ".npz":
      path = path.with_suffix(path.suffix + ".npz") if path.suffix else path.with_suffix(".npz")
    if path.exists() and not overwrite:
      raise FtmError("file exists; pass overwrite=True (CLI: --force) to replace it", source=path)
    for name in ARRAYS:
      if not np.all(np.isfinite(np.asarray(getattr(self, name), dtype=np.float64))):
        raise FtmError(f"refusing to save non-finite values in '{name}'", source=path, field=name)
    meta = dict(self.metadata)
    meta.update(schema=SCHEMA, finger=self.finger, joint_names=list(self.joint_names),
                origin=[float(x) for x in self.origin], voxel_size=float(self.voxel_size),
                shape=list(self.shape), r_max=float(self.r_max), units=UNITS)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {name: np.asarray(getattr(self, name)) for name in ARRAYS}
    arrays["directions"] = np.asarray(self.directions)
    arrays["weights"] = np.asarray(self.weights)
    tmp = path.with_name(path.name + ".part")
    with open(tmp, "wb") as fh:
      np.savez_compressed(fh, metadata=np.asarray(json.dumps(meta)), **arrays)
    tmp.replace(path)
    return path


def load_map(path) -> FtmMap:
  """Read a map written by :meth:`FtmMap.save`.

  Raises:
    FtmError: for a missing or damaged file, a file of another schema, or missing/inconsistent
      arrays, naming the file and the field.
  """
  path = Path(path)
  if not path.is_file():
    raise FtmError("map file not found", source=path)
  try:
    with np.load(path, allow_pickle=False) as z:
      data = {k: z[k] for k in z.files}
  except (zipfile.BadZipFile, zlib.error, OSError, ValueError, EOFError) as e:
    raise FtmError(f"not a readable ftm_jax map (damaged or not an .npz file): {e}",
                   source=path) from None
  if "metadata" not in data:
    raise FtmError("not an ftm_jax map: no metadata", source=path, field="metadata")
  try:
    meta = json.loads(str(data["metadata"]))
  except json.JSONDecodeError as e:
    raise FtmError(f"damaged metadata: {e}", source=path, field="metadata") from None
  if meta.get("schema") != SCHEMA:
    raise FtmError(f"map schema {meta.get('schema')!r} is not supported (this ftm_jax reads schema "
                   f"{SCHEMA})", source=path, field="schema")
  missing = [k for k in ARRAYS + ("directions", "weights") if k not in data]
  if missing:
    raise FtmError(f"missing arrays {missing}", source=path, field=missing[0])
  shape = tuple(meta["shape"])
  for k in ARRAYS:
    if data[k].shape[:3] != shape:
      raise FtmError(f"array shape {data[k].shape} does not match the grid {shape}", source=path,
                     field=k)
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
  """Save several maps as ``directory/<finger>.npz``."""
  return [m.save(Path(directory) / f"{name}.npz", overwrite=overwrite) for name, m in maps.items()]


def load_maps(directory) -> dict:
  """Load every ``*.npz`` map in a directory, by finger name."""
  paths = sorted(Path(directory).glob("*.npz"))
  if not paths:
    raise FtmError("no .npz maps in directory", source=directory)
  maps = [load_map(p) for p in paths]
  return {m.finger: m for m in maps}
