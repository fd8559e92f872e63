"""The interactive 3D viewer of FtM maps: a plotly figure, and a self-contained HTML page around it.

:func:`view` is the entry point (also ``ftm_jax.view``, the notebook entry point): it returns the
plotly figure of every finger's reachable voxels in the hand frame, coloured by FI, DMI, JLI or FtM,
with the hand's geoms drawn for context at a chosen pose, and, given a path, writes one HTML file
holding plotly.js and the data (it works offline). The page adds controls (``viewer.js`` beside this
module): a checkbox per finger, the metric, a threshold (voxels at or above a value), a slice plane
along X, Y or Z; hovering a voxel shows its metrics, peak forces and stored joint angles.

What a page holds (the level of detail, :func:`lod_voxels`): ``full``, every reachable voxel;
``surface``, only those with an unreachable face neighbour (the workspace's shell: a cut then shows
that shell, not the interior); an integer ``k``, one voxel in k along each axis. ``auto`` (the
default) is ``full`` up to :data:`AUTO_FULL_LIMIT` voxels and the stride :data:`AUTO_ABOVE_LIMIT`
above. What
is drawn (:func:`drawn_mask`): of the voxels the controls show, those with a face neighbour not
shown; the opaque markers hide the others, and a cut or a threshold exposes new ones, which are
then drawn. Page sizes and load times: ``benchmarks/results/view-page.json``
(``python -m benchmarks.view_page``).

Imports plotly (the ``view`` extra) at module level; nothing in the core imports this module.
"""

from __future__ import annotations

import base64
import html
import importlib.resources
import json
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import plotly.graph_objects as go
from plotly.offline import get_plotlyjs

from ftm_jax import files
from ftm_jax.errors import FtmError
from ftm_jax.hand.model import Hand
from ftm_jax.hand.mujoco_c import mj_data_at
from ftm_jax.maps.ftm_map import FtmMap

#: The metrics a map viewer colours by: (key, label, unit).
METRICS = (("ftm", "FtM", "N"), ("fi", "FI", "N"), ("dmi", "DMI", ""), ("jli", "JLI", ""))
#: Columns of a map voxel's hover data, before its peak forces and joint angles.
MAP_COLUMNS = ("fi", "dmi", "jli", "ftm", "radius")
#: Levels of detail by name (an integer k >= 2 is a stride).
LODS = ("auto", "full", "surface")
#: ``lod="auto"`` puts every reachable voxel in the page up to this many (over all fingers), and
#: one voxel in :data:`AUTO_ABOVE_LIMIT` along each axis above it: a finger at 2 mm (30,000-77,000
#: voxels) or a whole hand at 4 mm is shown in full, the whole hand at 2 mm (229,009 voxels) at
#: stride 2. Why (README, "Looking at the maps"; benchmarks/results/view-page.json): in full that
#: page is about four times the size and draws about five times the voxels of stride 2, and turns
#: about half as fast; "surface" is no lighter to draw than "full" (which draws only the visible,
#: surface, voxels too), and it loses the interior that a cut shows.
AUTO_FULL_LIMIT = 100_000
AUTO_ABOVE_LIMIT = 2
#: Colour scale of the metrics, and of differences (red: negative, grey: 0, blue: positive; the
#: grey keeps unchanged voxels visible on the light background).
SEQUENTIAL = "Viridis"
DIVERGING = [[0.0, "#b2182b"], [0.25, "#ef8a62"], [0.5, "#bdbdbd"], [0.75, "#67a9cf"],
             [1.0, "#2166ac"]]
#: Geom types drawn for the hand (mesh, plane, height-field and SDF geoms are skipped).
PRIMITIVES = {int(getattr(mujoco.mjtGeom, f"mjGEOM_{k.upper()}")): k
              for k in ("sphere", "capsule", "ellipsoid", "cylinder", "box")}
HAND_COLOR = "#b9bec6"


@dataclass(frozen=True)
class Cloud:
  """One toggleable set of voxels of a viewer (a finger), on a lattice.

  Attributes:
    name: what the checkbox and the legend say.
    ijk: (N, 3) lattice indices of the voxels (grid indices divided by the level-of-detail stride).
    origin: (3,) centre of lattice index (0, 0, 0), hand frame (mm).
    step: distance between lattice neighbours (mm): the voxel size times the stride.
    data: (N, K) per-voxel values: the fields' columns first, then whatever the hover shows.
    hovertemplate: plotly hover template over ``customdata`` (``data``'s rows).
    reachable: the cloud's voxel count before the level of detail.
    label_at: (3,) where the cloud's name is written (mm).
    label: the text written there.
    stride: the level-of-detail stride (markers grow with it, so that sparser voxels still close).
  """
  name: str
  ijk: np.ndarray
  origin: np.ndarray
  step: float
  data: np.ndarray
  hovertemplate: str
  reachable: int
  label_at: np.ndarray
  label: str
  stride: int = 1

  @property
  def xyz(self) -> np.ndarray:
    """(N, 3) voxel centres (mm, float32)."""
    return (np.asarray(self.origin, np.float64) + self.step * self.ijk).astype(np.float32)


@dataclass(frozen=True)
class Field:
  """A quantity the viewer colours by and thresholds on: column ``column`` of every cloud's data.

  Attributes:
    key: short name (``ftm``, ``fi``, ...).
    title: colour-bar title.
    unit: unit shown beside the threshold.
    column: column of the clouds' data.
    colorscale: a plotly colour scale (a name, or a list of ``[position, colour]``).
    cmin, cmax: the colour range.
    absolute: thresholds compare ``|value|`` (differences) instead of ``value``.
    quantiles: (201,) the 0, 0.5, ..., 100th percentiles of the thresholded quantity over all clouds
      (the threshold slider moves through them).
  """
  key: str
  title: str
  unit: str
  column: int
  colorscale: str | list
  cmin: float
  cmax: float
  absolute: bool
  quantiles: np.ndarray


# ----------------------------------------------------------------------------- level of detail

def parse_lod(value, field: str = "lod") -> str | int:
  """``"auto" | "full" | "surface"`` or a stride ``k >= 2`` (an int or its digits).

  Args:
    value: the level of detail.
    field: the name errors give it (the CLI's ``--lod``).

  Returns:
    The name, or the stride as an int.

  Raises:
    FtmError: for anything else.
  """
  if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
    k = int(value)
  elif isinstance(value, str) and value in LODS:
    return value
  elif isinstance(value, str) and value.strip().isdigit():
    k = int(value)
  else:
    raise FtmError(f"level of detail must be one of {', '.join(LODS)} or a stride >= 2, got "
                   f"{value!r}", field=field)
  if k < 2:
    raise FtmError(f"a level-of-detail stride must be >= 2 (1 is 'full'), got {k}", field=field)
  return k


def surface_mask(keep: np.ndarray) -> np.ndarray:
  """Voxels of a 3D mask with at least one face neighbour outside it (or off the grid)."""
  r = np.asarray(keep, bool)
  p = np.pad(r, 1, constant_values=False)
  inner = np.ones_like(r)
  for ax in range(3):
    for step in (-1, 1):
      inner &= np.roll(p, step, axis=ax)[1:-1, 1:-1, 1:-1]
  return r & ~inner


def lattice_surface(ijk: np.ndarray, keep: np.ndarray) -> np.ndarray:
  """Which of the kept lattice points (``ijk`` (N, 3) ints, ``keep`` (N,) bool) have a face
  neighbour that is not kept: the ones that can be seen when the kept voxels are drawn opaque."""
  ijk = np.asarray(ijk, np.int64)
  keep = np.asarray(keep, bool)
  if not keep.any():
    return keep.copy()
  lo = ijk.min(axis=0)
  grid = np.zeros(tuple(ijk.max(axis=0) - lo + 1), bool)
  grid[tuple((ijk[keep] - lo).T)] = True
  return keep & surface_mask(grid)[tuple((ijk - lo).T)]


def lod_for_count(voxels: int, lod) -> str | int:
  """The level of detail ``lod`` stands for with this many voxels (``auto``: ``full`` up to
  :data:`AUTO_FULL_LIMIT`, :data:`AUTO_ABOVE_LIMIT` above)."""
  lod = parse_lod(lod)
  if lod != "auto":
    return lod
  return "full" if voxels <= AUTO_FULL_LIMIT else AUTO_ABOVE_LIMIT


def resolve_lod(maps: dict, lod) -> str | int:
  """The level of detail ``lod`` stands for with these maps (``auto`` by their reachable voxels)."""
  return lod_for_count(sum(m.num_reachable for m in maps.values()), lod)


def lod_voxels(m: FtmMap, lod) -> tuple[np.ndarray, int]:
  """The voxels of ``m`` a page holds at a level of detail, and the lattice stride.

  Args:
    m: the map.
    lod: ``full`` (every reachable voxel), ``surface`` (reachable voxels with an unreachable face
      neighbour) or a stride k (voxels whose grid indices are all multiples of k); resolve ``auto``
      first (:func:`resolve_lod`).

  Returns:
    ``(mask (nx, ny, nz) bool, stride)``.
  """
  lod = parse_lod(lod)
  reach = np.asarray(m.reachable, bool)
  if lod == "full":
    return reach, 1
  if lod == "surface":
    return surface_mask(reach), 1
  if lod == "auto":
    raise FtmError("resolve 'auto' with resolve_lod(maps, lod) first", field="lod")
  return reach & np.all(np.indices(m.shape) % lod == 0, axis=0), lod


def describe_lod(lod) -> str:
  """What a resolved level of detail puts in the page, in words."""
  if lod == "full":
    return "every reachable voxel"
  if lod == "surface":
    return ("only the workspace's surface voxels (its interior is not in the page: a cut shows the "
            "shell; use lod 'full' or a stride to cut through it)")
  return f"one voxel in {lod} along each axis ({lod ** 3} times fewer)"


def shown_mask(cloud: Cloud, field: Field, threshold: float = 0.0, cut=None) -> np.ndarray:
  """The voxels of a cloud that pass a threshold and a cut (what the page's controls select).

  Args:
    cloud: the cloud.
    field: the field thresholded (``|value|`` if ``field.absolute``).
    threshold: keep values at or above this.
    cut: None, or ``(axis, position_mm, mode)``: axis 0/1/2 or ``"x"``/``"y"``/``"z"``, mode
      ``layer`` (the one layer of voxels at the position), ``below`` (coordinate <= position) or
      ``above``.

  Returns:
    (N,) bool.
  """
  v = cloud.data[:, field.column] if len(cloud.data) else np.zeros(0, np.float32)
  keep = (np.abs(v) if field.absolute else v) >= threshold
  if cut is not None:
    axis, pos, mode = cut
    axis = "xyz".index(axis.lower()) if isinstance(axis, str) else int(axis)
    d = cloud.xyz[:, axis].astype(np.float64) - float(pos)
    if mode == "layer":
      keep &= np.abs(d) <= cloud.step / 2
    elif mode == "below":
      keep &= d <= 1e-6
    elif mode == "above":
      keep &= d >= -1e-6
    else:
      raise FtmError(f"cut mode must be layer, below or above, got {mode!r}", field="cut")
  return keep


def drawn_mask(cloud: Cloud, field: Field, threshold: float = 0.0, cut=None) -> np.ndarray:
  """The voxels drawn: those shown (:func:`shown_mask`) with a face neighbour not shown. Opaque
  markers hide the others, so the picture is the same with far fewer points; a cut or a threshold
  makes new voxels visible, and they are then drawn (the page recomputes this on every change)."""
  return lattice_surface(cloud.ijk, shown_mask(cloud, field, threshold, cut))


# ------------------------------------------------------------------------------------ the hand

def best_ftm_pose(maps: dict) -> dict:
  """Finger -> the stored configuration of its best-FtM voxel (fingers without voxels left out)."""
  out = {}
  for m in maps.values():
    if m.num_reachable:
      k = int(np.argmax(np.where(m.reachable, m.ftm, -np.inf)))
      out[m.finger] = np.asarray(m.q.reshape(-1, m.q.shape[-1])[k], np.float64)
  return out


def resolve_pose(maps: dict, hand: Hand, pose) -> dict:
  """The finger configurations the hand is drawn at.

  Args:
    maps: finger -> FtmMap.
    hand: the hand.
    pose: ``"best"`` (each mapped finger at its best-FtM voxel's configuration), ``"qpos0"`` (the
      model's reference configuration), or a dict finger -> (m,) configuration.

  Returns:
    finger -> (m,) configuration; fingers not named stay at ``hand.qpos0``.

  Raises:
    FtmError: for an unknown pose name, an unknown finger, or a configuration of the wrong length.
  """
  if isinstance(pose, str):
    if pose == "qpos0":
      return {}
    if pose != "best":
      raise FtmError(f"pose must be 'best', 'qpos0' or a dict finger -> q, got {pose!r}",
                     field="pose")
    for m in maps.values():
      f = hand.finger(m.finger)
      if tuple(f.joint_names) != tuple(m.joint_names):
        raise FtmError(f"the map's joints {list(m.joint_names)} are not the hand's "
                       f"{list(f.joint_names)}: is this the hand the map was made from?",
                       source=hand.source, finger=m.finger)
    pose = best_ftm_pose(maps)
  out = {}
  for name, q in pose.items():
    q = np.asarray(q, np.float64).reshape(-1)
    if q.shape != (hand.finger(name).num_joints,):
      raise FtmError(f"configuration of length {q.size}, the finger has "
                     f"{hand.finger(name).num_joints} joints", finger=name, field="pose")
    out[name] = q
  return out


def _revolved(profile, segments=16):
  """Vertices and triangles of a surface of revolution about z through ``profile`` ((rho, z) rows,
  from the top pole down)."""
  phi = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
  rho, z = np.asarray(profile, np.float64).T
  verts = np.stack([rho[:, None] * np.cos(phi), rho[:, None] * np.sin(phi),
                    np.repeat(z[:, None], segments, axis=1)], axis=-1).reshape(-1, 3)
  rows, faces = len(profile), []
  for a in range(rows - 1):
    for s in range(segments):
      p, q = a * segments + s, a * segments + (s + 1) % segments
      faces += [(p, q, p + segments), (q, q + segments, p + segments)]
  return verts, np.asarray(faces, np.int64)


def primitive_mesh(kind: str, size) -> tuple[np.ndarray, np.ndarray]:
  """A triangle mesh of a MuJoCo primitive in its geom frame.

  Args:
    kind: ``sphere``, ``capsule``, ``ellipsoid``, ``cylinder`` or ``box``.
    size: the geom's ``size`` (MuJoCo's meaning: radius, half-length along z, half-extents).

  Returns:
    ``(vertices (V, 3), faces (F, 3))``.
  """
  size = np.asarray(size, np.float64)
  if kind == "box":
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return corners * size[:3], faces
  if kind == "cylinder":
    r, h = size[0], size[1]
    return _revolved([(0.0, h), (r, h), (r, -h), (0.0, -h)])
  rings = 6
  up = [(np.cos(t), np.sin(t)) for t in np.linspace(np.pi / 2, 0.0, rings + 1)]
  down = [(c, -s) for c, s in reversed(up)]
  if kind == "ellipsoid":
    v, f = _revolved(up + down[1:])
    return v * size[:3], f
  r, h = size[0], (size[1] if kind == "capsule" else 0.0)
  return _revolved([(r * c, r * s + h) for c, s in up] + [(r * c, r * s - h) for c, s in down])


def hand_geometry(hand: Hand, q: dict) -> tuple[np.ndarray, np.ndarray]:
  """The hand's primitive geoms at a configuration, as one triangle mesh in the hand frame.

  Positions come from MuJoCo's C API (:func:`~ftm_jax.hand.mujoco_c.mj_data_at`) and are moved into
  the hand frame, ``x_hand = R^T (x_world - o)``. Mesh, plane, height-field and SDF geoms and
  invisible geoms (alpha 0) are skipped; in models whose visual geoms are meshes (Menagerie's) the
  primitives drawn are the collision geoms.

  Args:
    hand: the hand.
    q: finger -> (m,) configuration (others at ``hand.qpos0``).

  Returns:
    ``(vertices (V, 3) in m, faces (F, 3))``; both empty if the model has no primitive geom.
  """
  m = hand.mj_model
  d = mj_data_at(hand, q)
  rot, org = np.asarray(hand.frame_rotation, np.float64), np.asarray(hand.frame_origin, np.float64)
  verts, faces, n = [], [], 0
  for g in range(m.ngeom):
    kind = PRIMITIVES.get(int(m.geom_type[g]))
    if kind is None or m.geom_rgba[g, 3] == 0:
      continue
    v, f = primitive_mesh(kind, m.geom_size[g])
    world = d.geom_xpos[g] + v @ d.geom_xmat[g].reshape(3, 3).T
    verts.append((world - org) @ rot)
    faces.append(f + n)
    n += len(v)
  if not verts:
    return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
  return np.concatenate(verts), np.concatenate(faces)


def hand_trace(hand: Hand, q: dict, name: str) -> go.Mesh3d:
  """The hand's geoms at ``q`` as a light plotly mesh (mm, hand frame)."""
  v, f = hand_geometry(hand, q)
  v = v * 1000.0
  return go.Mesh3d(x=v[:, 0], y=v[:, 1], z=v[:, 2], i=f[:, 0], j=f[:, 1], k=f[:, 2],
                   color=HAND_COLOR, opacity=0.4, flatshading=False, name=name, showlegend=True,
                   hoverinfo="skip", lighting=dict(ambient=0.55, diffuse=0.7, specular=0.15),
                   showscale=False)


# ------------------------------------------------------------------------------ clouds, fields

def _quantiles(values: np.ndarray) -> np.ndarray:
  if values.size == 0:
    return np.zeros(201)
  return np.percentile(values.astype(np.float64), np.linspace(0, 100, 201))


def make_field(key, title, unit, column, values, *, diverging=False) -> Field:
  """A :class:`Field` over a list of value arrays (one per cloud): colour range 0 to the 99th
  percentile (symmetric about 0 at the 99th percentile of ``|value|`` for a diverging field)."""
  vals = np.concatenate([np.asarray(v, np.float64).ravel() for v in values] or [np.zeros(0)])
  mag = np.abs(vals) if diverging else vals
  top = float(np.percentile(mag, 99)) if mag.size else 1.0
  top = top if top > 0 else (float(mag.max()) if mag.size and mag.max() > 0 else 1.0)
  return Field(key=key, title=title, unit=unit, column=column,
               colorscale=DIVERGING if diverging else SEQUENTIAL,
               cmin=-top if diverging else 0.0, cmax=top, absolute=diverging,
               quantiles=_quantiles(mag))


def label_points(centres: list[np.ndarray]) -> list[np.ndarray]:
  """Where each cloud's name goes: its voxel farthest from the middle of all clouds, so that the
  labels spread outwards."""
  nonempty = [c for c in centres if len(c)]
  mid = np.concatenate(nonempty).mean(axis=0) if nonempty else np.zeros(3)
  return [c[int(np.argmax(np.linalg.norm(c - mid, axis=1)))] if len(c) else mid for c in centres]


def lattice_of(m: FtmMap, mask: np.ndarray, stride: int) -> tuple[np.ndarray, np.ndarray, float]:
  """The lattice of the voxels ``mask`` of ``m`` at a stride: ``(ijk (N, 3), origin (3,) mm,
  step mm)``, in the C order of the map's arrays."""
  idx = np.argwhere(mask)
  return idx // stride, np.asarray(m.origin, np.float64) * 1000.0, m.voxel_size * 1000.0 * stride


def map_clouds(maps: dict, lod) -> tuple[list[Cloud], list[Field]]:
  """The clouds (one per finger) and fields (FtM, FI, DMI, JLI) of a map viewer.

  Args:
    maps: finger -> FtmMap.
    lod: a resolved level of detail (:func:`resolve_lod`).

  Returns:
    ``(clouds, fields)``; each cloud's data columns are :data:`MAP_COLUMNS`, then the peak forces
    along each direction, then the stored joint angles.
  """
  parts = []
  for m in maps.values():
    keep, stride = lod_voxels(m, lod)
    ijk, origin, step = lattice_of(m, keep, stride)
    cols = [np.asarray(getattr(m, c))[keep][:, None] for c in MAP_COLUMNS]
    data = np.concatenate(cols + [np.asarray(m.peak_forces)[keep], np.asarray(m.q)[keep]],
                          axis=1).astype(np.float32)
    parts.append((m, ijk, origin, step, data))
  labels = label_points([(o + s * ijk).astype(np.float64) for _, ijk, o, s, _ in parts])
  clouds = []
  for (m, ijk, origin, step, data), at in zip(parts, labels):
    r, nq = m.peak_forces.shape[-1], m.q.shape[-1]
    c0 = len(MAP_COLUMNS)
    peaks = [f"d{i + 1} %{{customdata[{c0 + i}]:.3g}}" for i in range(r)]
    joints = [f"{html.escape(j)} %{{customdata[{c0 + r + i}]:+.3f}}"
              for i, j in enumerate(m.joint_names[:nq])]
    lines = [f"<b>{html.escape(m.finger)}</b>  (%{{x:.1f}}, %{{y:.1f}}, %{{z:.1f}}) mm",
             "FtM %{customdata[3]:.3g} N   FI %{customdata[0]:.3g} N",
             "DMI %{customdata[1]:.3f}   JLI %{customdata[2]:.3f}   "
             "R(P<sub>acc</sub>) %{customdata[4]:.3g} m/s²",
             "peak forces (N):"] + ["  " + ", ".join(peaks[i:i + 3]) for i in range(0, r, 3)]
    lines += ["stored q (rad):"] + ["  " + ", ".join(joints[i:i + 3]) for i in range(0, nq, 3)]
    best = float(m.ftm[m.reachable].max()) if m.num_reachable else 0.0
    clouds.append(Cloud(name=m.finger, ijk=ijk, origin=origin, step=step, data=data,
                        hovertemplate="<br>".join(lines) + "<extra></extra>",
                        reachable=m.num_reachable, label_at=at,
                        label=f"{m.finger} (best FtM {best:.3g} N)",
                        stride=int(round(step / (m.voxel_size * 1000.0)))))
  fields = [make_field(key, f"{label} ({unit})" if unit else label, unit, MAP_COLUMNS.index(key),
                       [np.asarray(getattr(m, key))[m.reachable] for m in maps.values()])
            for key, label, unit in METRICS]
  return clouds, fields


# -------------------------------------------------------------------------------------- figure

def colorbar_title(f: Field) -> str:
  """A field's colour-bar title, saying where the scale is clipped."""
  clip = "|value|" if f.absolute else "value"
  return (f"{html.escape(f.title)}<br><span style=\"font-size:10px;color:#5f6368\">scale clipped "
          f"at the 99th<br>percentile of the {clip}</span>")


def _bounds(clouds: list[Cloud], extra_points: list[np.ndarray]) -> np.ndarray:
  pts = [c.xyz for c in clouds if len(c.ijk)] + [p for p in extra_points if len(p)]
  if not pts:
    return np.array([[-1.0, 1.0]] * 3)
  allp = np.concatenate(pts).astype(np.float64)
  lo, hi = allp.min(axis=0), allp.max(axis=0)
  pad = 0.04 * float((hi - lo).max()) + 2.0
  return np.stack([lo - pad, hi + pad], axis=1)


def build_figure(clouds: list[Cloud], fields: list[Field], *, field: str, extras=(),
                 title: str = "", menus: bool = True, threshold: float = 0.0, cut=None,
                 draw: bool = True, marker_size: float = 3.0, height: int = 760) -> go.Figure:
  """The plotly figure of a viewer: a 3D scatter per cloud on one colour axis (the drawn voxels,
  :func:`drawn_mask`), its name as a scene annotation, ``extras`` (e.g. the hand) and an (initially
  hidden) slice plane, on equal axes.

  Args:
    clouds: the clouds.
    fields: the fields; ``field`` names the one coloured by.
    field: key of the initial field.
    extras: more plotly traces, drawn after the clouds.
    title: figure title.
    menus: add a plotly dropdown switching the field (for notebooks, without a threshold or cut;
      the page has its own controls).
    threshold: draw only voxels whose field (``|field|`` for a difference) is at least this.
    cut: a cut, as in :func:`shown_mask`.
    draw: put the voxels in the traces; False leaves them empty for the page's script to fill.
    marker_size: voxel marker size (px) at stride 1 (times ``stride ** 0.6`` above).
    height: figure height (px).

  Returns:
    The figure. Trace order: clouds, extras, slice plane; ``scene.annotations[i]`` names cloud i.

  Raises:
    FtmError: for an unknown field or a bad cut.
  """
  keys = [f.key for f in fields]
  if field not in keys:
    raise FtmError(f"unknown metric {field!r}; choose one of {keys}", field="metric")
  fld = fields[keys.index(field)]
  fig = go.Figure()
  for c in clouds:
    sel = drawn_mask(c, fld, threshold, cut) if draw else np.zeros(len(c.ijk), bool)
    xyz, data = c.xyz[sel], c.data[sel]
    fig.add_trace(go.Scatter3d(
        x=xyz[:, 0], y=xyz[:, 1], z=xyz[:, 2], mode="markers", name=c.name, legendgroup=c.name,
        customdata=data, hovertemplate=c.hovertemplate,
        marker=dict(size=marker_size * c.stride ** 0.6, symbol="square", color=data[:, fld.column],
                    coloraxis="coloraxis", line=dict(width=0))))
  for t in extras:
    fig.add_trace(t)
  bounds = _bounds(clouds, [np.stack([t.x, t.y, t.z], 1) for t in extras
                            if isinstance(t, go.Mesh3d) and t.x is not None and len(t.x)])
  fig.add_trace(go.Scatter3d(x=[0] * 5, y=[0] * 5, z=[0] * 5, mode="lines", visible=False,
                             line=dict(color="#1a73e8", width=4), hoverinfo="skip",
                             name="slice plane", showlegend=False))
  span = bounds[:, 1] - bounds[:, 0]
  axis = lambda a: dict(title=dict(text=f"{a} (mm)"), range=list(bounds["XYZ".index(a)]),
                        backgroundcolor="#f7f8fa", gridcolor="#dde1e6", zerolinecolor="#c4c9d0")
  fig.update_layout(
      title=dict(text=html.escape(title), x=0.01, font=dict(size=16)), height=height,
      template="plotly_white", margin=dict(l=0, r=0, t=40 if title else 10, b=0), uirevision="ftm",
      legend=dict(x=0.01, y=0.98, bgcolor="rgba(255,255,255,0.7)", itemsizing="constant"),
      coloraxis=dict(colorscale=fld.colorscale, cmin=fld.cmin, cmax=fld.cmax,
                     colorbar=dict(title=dict(text=colorbar_title(fld)), len=0.75, thickness=16)),
      scene=dict(xaxis=axis("X"), yaxis=axis("Y"), zaxis=axis("Z"), aspectmode="manual",
                 aspectratio=dict(zip("xyz", (span / span.max()).tolist())),
                 camera=dict(eye=dict(x=-1.25, y=-1.35, z=0.85), up=dict(x=0, y=0, z=1)),
                 annotations=[dict(x=float(c.label_at[0]), y=float(c.label_at[1]),
                                   z=float(c.label_at[2]), text=html.escape(c.label),
                                   showarrow=True, arrowcolor="#5f6368", arrowwidth=1,
                                   ax=12 * (k % 2) - 6, ay=-26 - 18 * (k % 3),
                                   font=dict(size=12, color="#202124"),
                                   bgcolor="rgba(255,255,255,0.75)")
                              for k, c in enumerate(clouds)]))
  if menus and threshold == 0 and cut is None:  # the drawn voxels are then the same for every field
    sels = [drawn_mask(c, fld) for c in clouds]
    buttons = [dict(label=f.title, method="update", args=[
        {"marker.color": [c.data[s, f.column] for c, s in zip(clouds, sels)]},
        {"coloraxis.colorscale": f.colorscale, "coloraxis.cmin": f.cmin, "coloraxis.cmax": f.cmax,
         "coloraxis.colorbar.title.text": colorbar_title(f)}, list(range(len(clouds)))])
               for f in fields]
    fig.update_layout(updatemenus=[dict(buttons=buttons, x=0.99, xanchor="right", y=0.99,
                                        active=keys.index(field))])
  return fig


# ---------------------------------------------------------------------------------------- page

def _asset(name: str) -> str:
  return importlib.resources.files("ftm_jax.io").joinpath(name).read_text(encoding="utf-8")


def _script_json(text: str) -> str:
  """JSON text made safe inside a ``<script>`` element."""
  return text.replace("</", "<\\/").replace("<!--", "<\\!--")


def _packed(a: np.ndarray, dtype: str) -> dict:
  """An array as ``{"dtype", "bdata"}``: little-endian bytes in base64 (decoded by viewer.js)."""
  kind = {"i2": "<i2", "i4": "<i4", "f4": "<f4"}[dtype]
  return {"dtype": dtype, "bdata": base64.b64encode(np.ascontiguousarray(a, kind).tobytes())
          .decode("ascii")}


def viewer_section(fig: go.Figure, clouds: list[Cloud], fields: list[Field], *, field: str,
                   element_id: str = "ftm-view", note: str = "") -> str:
  """The HTML of one viewer: its controls, the plot, and the data, mounted by ``viewer.js`` (which
  draws :func:`drawn_mask`'s voxels again after every change of a control).

  Args:
    fig: the figure from :func:`build_figure` with ``draw=False, menus=False``.
    clouds: its clouds, in trace order.
    fields: its fields.
    field: the initial field's key.
    element_id: the viewer's element id (unique in the page).
    note: a line of HTML under the plot.

  Returns:
    An HTML fragment.
  """
  bounds = [list(fig.layout.scene[a].range) for a in ("xaxis", "yaxis", "zaxis")]
  packed = []
  for i, c in enumerate(clouds):
    wide = len(c.ijk) and (np.abs(c.ijk).max() > np.iinfo(np.int16).max)
    packed.append({"name": c.name, "trace": i, "annotation": i, "n": int(len(c.ijk)),
                   "columns": int(c.data.shape[1]), "reachable": int(c.reachable),
                   "origin": [float(x) for x in c.origin], "step": float(c.step),
                   "ijk": _packed(c.ijk, "i4" if wide else "i2"), "data": _packed(c.data, "f4")})
  cfg = {"clouds": packed,
         "fields": [{"key": f.key, "title": f.title, "unit": f.unit, "column": f.column,
                     "colorscale": f.colorscale, "cmin": f.cmin, "cmax": f.cmax,
                     "colorbar_title": colorbar_title(f), "absolute": f.absolute,
                     "quantiles": [float(x) for x in f.quantiles]}
                    for f in fields],
         "field": [f.key for f in fields].index(field), "plane_trace": len(fig.data) - 1,
         "bounds": bounds, "slice_step": min((c.step for c in clouds), default=1.0)}
  eid = html.escape(element_id, quote=True)
  return (f'<section class="ftm-viewer" id="{eid}">\n<div class="ftm-controls"></div>\n'
          f'<div class="ftm-plot"></div>\n<p class="ftm-note">{note}</p>\n'
          f'<script type="application/json" class="ftm-figure">{_script_json(fig.to_json())}'
          f'</script>\n<script type="application/json" class="ftm-config">'
          f'{_script_json(json.dumps(cfg))}</script>\n'
          f'<script>ftmViewer.mount("{eid}");</script>\n</section>\n')


def figure_section(fig: go.Figure, element_id: str) -> str:
  """The HTML of a plain plotly figure (no controls) inside a page made by :func:`page`."""
  eid = html.escape(element_id, quote=True)
  return (f'<div class="ftm-figure-plain" id="{eid}"></div>\n<script type="application/json" '
          f'id="{eid}-data">{_script_json(fig.to_json())}</script>\n'
          f'<script>ftmViewer.plain("{eid}");</script>\n')


def page(title: str, body: str) -> str:
  """A complete HTML document: plotly.js and the viewer's script and style embedded (no network).

  Args:
    title: the document title (plain text).
    body: the HTML of its sections (:func:`viewer_section`, :func:`figure_section`, tables).

  Returns:
    The document.
  """
  return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
          f"<title>{html.escape(title)}</title>\n"
          "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
          f"<style>\n{_asset('viewer.css')}</style>\n"
          f"<script>{get_plotlyjs()}</script>\n<script>\n{_asset('viewer.js')}</script>\n"
          f"</head>\n<body>\n{body}</body>\n</html>\n")


def write_page(path, text: str, *, overwrite: bool = False) -> Path:
  """Write an HTML page, refusing to replace an existing file unless ``overwrite``.

  Returns:
    The path written.

  Raises:
    FtmError: if the file exists (and not ``overwrite``), the path is a directory, or it cannot be
      written.
  """
  path = Path(path)
  if path.is_dir():
    raise FtmError("is a directory; give a file name such as maps.html", source=path)
  if path.exists() and not overwrite:
    raise FtmError("file exists; pass overwrite=True (CLI: --force) to replace it", source=path)
  try:
    path.parent.mkdir(parents=True, exist_ok=True)
  except OSError as e:
    raise FtmError(f"cannot write the page: {e.strerror or e}", source=path) from None
  try:
    files.write_text(path, text, overwrite=overwrite)
  except FileExistsError:
    raise FtmError("file exists; pass overwrite=True (CLI: --force) to replace it",
                   source=path) from None
  except OSError as e:
    raise FtmError(f"cannot write the page: {e.strerror or e}", source=path) from None
  return path


def as_maps(maps) -> dict:
  """``maps`` as a dict finger -> FtmMap (an FtmMap becomes a one-finger dict).

  Raises:
    FtmError: for anything else, or an empty dict.
  """
  if isinstance(maps, FtmMap):
    return {maps.finger: maps}
  if isinstance(maps, dict) and maps and all(isinstance(m, FtmMap) for m in maps.values()):
    return {m.finger: m for m in maps.values()}
  raise FtmError("expected an FtmMap or a non-empty dict finger -> FtmMap")


def _about(maps: dict, hand: Hand | None, lod, held: int) -> str:
  """The page's "about" block: where the maps came from and what each hover value means."""
  first = next(iter(maps.values()))
  meta = first.metadata
  rows = []
  for m in maps.values():
    d = np.asarray(m.directions)
    dirs = "; ".join(f"d{i + 1} = ({v[0]:+.2f}, {v[1]:+.2f}, {v[2]:+.2f})" for i, v in enumerate(d))
    rows.append(f"<tr><td>{html.escape(m.finger)}</td><td>{m.num_reachable:,}</td>"
                f"<td>{html.escape(', '.join(m.joint_names))}</td><td>{m.r_max:.4g}</td>"
                f"<td class=\"ftm-dirs\">{dirs}</td></tr>")
  hand_txt = (f"hand <b>{html.escape(hand.name)}</b> drawn from {html.escape(str(hand.mjcf))} "
              "(its sphere, capsule, cylinder, ellipsoid and box geoms)"
              if hand is not None else "no hand drawn")
  total = sum(m.num_reachable for m in maps.values())
  return ("<details class=\"ftm-about\"><summary>About these maps</summary>\n"
          f"<p>{html.escape(str(meta.get('hand', '?')))} hand, {first.voxel_size * 1000:g} mm "
          f"voxels, method {html.escape(str(meta.get('method', '?')))}, "
          f"{meta.get('candidates', '?')} candidates, {html.escape(str(meta.get('dtype', '?')))}; "
          f"{hand_txt}. The page holds {held:,} of the {total:,} reachable voxels "
          f"({html.escape(describe_lod(lod))}); of those it draws the ones that can be seen (a "
          "face neighbour hidden by the controls or unreachable), again after every change. "
          "Positions are voxel centres in the hand frame; hover values are those of the voxel's "
          "stored best configuration: FI and the peak forces (N) along each direction "
          "d<sub>i</sub> of D, DMI = R / R<sub>max</sub>, JLI, FtM (N), and its joint angles.</p>\n"
          "<table class=\"ftm-table\"><tr><th>finger</th><th>reachable</th>"
          "<th>joints (stored q order)</th><th>R<sub>max</sub> (m/s²)</th>"
          "<th>directions D (hand frame)</th></tr>\n" + "\n".join(rows) + "\n</table></details>\n")


def view(maps, path=None, *, metric: str = "ftm", lod="auto", hand: Hand | None = None,
         pose="best", threshold: float = 0.0, cut=None, title: str | None = None,
         overwrite: bool = False) -> go.Figure:
  """The 3D viewer of FtM maps: the notebook entry point (``ftm_jax.view(maps)``) and the page.

  Args:
    maps: an FtmMap or a dict finger -> FtmMap, all in one hand frame.
    path: if given, write the self-contained HTML page (controls, plotly.js, data) there.
    metric: ``ftm`` (default), ``fi``, ``dmi`` or ``jli``: the initial colouring.
    lod: level of detail: ``auto`` (default), ``full``, ``surface`` or a stride k >= 2
      (:func:`lod_voxels`, :data:`AUTO_FULL_LIMIT`).
    hand: the hand drawn for context (None: no hand). ``ftm-jax view`` loads it from the maps'
      metadata.
    pose: the configuration the hand is drawn at: ``best``, ``qpos0`` or a dict finger -> q
      (:func:`resolve_pose`).
    threshold: in the returned figure, draw only voxels whose metric is at least this.
    cut: in the returned figure, a cut ``(axis, position_mm, mode)`` (:func:`shown_mask`).
    title: figure and page title.
    overwrite: replace an existing page.

  Returns:
    The plotly figure (in a notebook it displays itself; ``fig.show()`` elsewhere), with a dropdown
    switching the metric when there is no threshold or cut. The page starts from the whole map and
    has controls for the threshold and the slice.

  Raises:
    FtmError: for a bad metric, level of detail, pose or cut, or a page that exists or cannot be
      written.
  """
  maps = as_maps(maps)
  used = resolve_lod(maps, lod)
  clouds, fields = map_clouds(maps, used)
  if metric not in [f.key for f in fields]:
    raise FtmError(f"unknown metric {metric!r}; choose one of {[f.key for f in fields]}",
                   field="metric")
  extras = []
  if hand is not None:
    q = resolve_pose(maps, hand, pose)
    what = ({"best": "best-FtM pose", "qpos0": "qpos0"}[pose] if isinstance(pose, str)
            else "given pose")
    extras.append(hand_trace(hand, q, f"hand ({what})"))
  first = next(iter(maps.values()))
  title = title or (f"{first.metadata.get('hand', 'hand')}: "
                    f"{', '.join(maps)} ({first.voxel_size * 1000:g} mm voxels)")
  fig = build_figure(clouds, fields, field=metric, extras=extras, title=title, menus=True,
                     threshold=threshold, cut=cut)
  if path is not None:
    page_fig = build_figure(clouds, fields, field=metric, extras=extras, menus=False, draw=False)
    held = sum(len(c.ijk) for c in clouds)
    note = ("Drag to turn, scroll to zoom, hover a voxel for its values; a checkbox or a legend "
            "entry hides a finger. The threshold slider moves through the metric's percentiles "
            "(type a value in the box for an exact one).")
    body = (f"<header><h1>{html.escape(title)}</h1></header>\n"
            + viewer_section(page_fig, clouds, fields, field=metric, note=note)
            + _about(maps, hand, used, held))
    write_page(path, page(title, body), overwrite=overwrite)
  return fig
