"""Pictures of FtM maps: the paper's Fig. 5 slices and Fig. 6-style 3D views of every finger.

Imports matplotlib (the ``plots`` extra); nothing in the core imports this module.

References:
  Li et al. 2024, Figs. 5 and 6.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ftm_jax import files
from ftm_jax.errors import FtmError
from ftm_jax.maps.ftm_map import FtmMap

PANELS = (("fi", "FI (eq. 17)", "N"), ("dmi", "DMI (eq. 20)", "-"),
          ("fi_dmi", "FI x DMI", "N"), ("jli", "JLI (eq. 23)", "-"), ("ftm", "FtM (eq. 24)", "N"))
AXES = "XYZ"


def _mpl():
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  return plt


def png_path(path) -> Path:
  """The file a figure saved to ``path`` is written to: ``path`` if it ends in ``.png`` (any case),
  else ``path`` with ``.png`` appended (``fig`` -> ``fig.png``, ``fig.jpg`` -> ``fig.jpg.png``).

  Args:
    path: the name given.

  Returns:
    The PNG path.
  """
  path = Path(path)
  return path if path.suffix.lower() == ".png" else path.with_name(path.name + ".png")


def save_png(fig, path, **savefig_kw) -> Path:
  """Save a matplotlib figure as PNG at :func:`png_path` ``(path)``, atomically (the file appears
  whole or not at all, :func:`ftm_jax.files.atomic_open`), and close the figure.

  Args:
    fig: the figure.
    path: the file name (``.png`` appended when missing).
    **savefig_kw: passed to ``fig.savefig`` (``dpi``, ``bbox_inches``).

  Returns:
    The path written.

  Raises:
    FtmError: the file cannot be written (naming it).
  """
  import matplotlib.pyplot as plt
  path = png_path(path)
  try:
    path.parent.mkdir(parents=True, exist_ok=True)
    with files.atomic_open(path, "wb") as fh:
      fig.savefig(fh, format="png", **savefig_kw)
  except OSError as e:
    raise FtmError(f"cannot write the picture: {e.strerror or e}", source=path) from None
  finally:
    plt.close(fig)
  return path


def check_slice(m: FtmMap, axis: int | None, index: int | None) -> tuple[int, int]:
  """The (axis, index) :func:`slice_figure` draws, checked against the map's grid.

  Args:
    m: the map.
    axis: 0, 1, 2 or None (:func:`default_slice`'s).
    index: a layer along the axis, or None (:func:`default_slice`'s).

  Returns:
    ``(axis, index)``.

  Raises:
    FtmError: the axis is not 0, 1 or 2, or the index is off the grid (naming the map's finger).
  """
  if axis is not None and (isinstance(axis, bool) or axis not in (0, 1, 2)):
    raise FtmError(f"expected 0 (X), 1 (Y) or 2 (Z), got {axis!r}", finger=m.finger, field="axis")
  if axis is None or index is None:
    a0, i0 = default_slice(m)
    axis = a0 if axis is None else axis
    index = i0 if index is None else index
  n = m.shape[axis]
  if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < n:
    raise FtmError(f"layer {index!r} is off the grid: along {AXES[axis]} (axis {axis}) the map has "
                   f"{n} layers, 0 to {n - 1}", finger=m.finger, field="index")
  return int(axis), int(index)


def default_slice(m: FtmMap) -> tuple[int, int]:
  """(axis, index): across the grid's thinnest axis, the layer with the most reachable voxels."""
  extent = [np.any(m.reachable, axis=tuple(a for a in range(3) if a != ax)).sum() for ax in range(3)]
  axis = int(np.argmin(extent))
  counts = m.reachable.sum(axis=tuple(a for a in range(3) if a != axis))
  return axis, int(np.argmax(counts))


def _field(m: FtmMap, name: str) -> np.ndarray:
  return m.fi * m.dmi if name == "fi_dmi" else getattr(m, name)


def slice_figure(m: FtmMap, path, *, axis: int | None = None, index: int | None = None,
                 title: str | None = None) -> Path:
  """The paper's Fig. 5 (II)-(VI): one slice of FI, DMI, FI*DMI, JLI and FtM, with colour bars.

  Args:
    m: the map.
    path: PNG to write.
    axis: axis normal to the slice (0 = X, 1 = Y, 2 = Z); default :func:`default_slice`.
    index: layer along that axis.
    title: figure title.

  Returns:
    The path written (:func:`png_path`).

  Raises:
    FtmError: the axis or the layer is off the grid (:func:`check_slice`), or the file cannot be
      written.
  """
  axis, index = check_slice(m, axis, index)
  plt = _mpl()
  plane = [a for a in range(3) if a != axis]
  coord = m.origin[axis] + m.voxel_size * index
  extent = []
  for a in plane:
    lo = (m.origin[a] - m.voxel_size / 2) * 1000
    extent += [lo, lo + m.shape[a] * m.voxel_size * 1000]
  fig, axs = plt.subplots(1, len(PANELS), figsize=(4.0 * len(PANELS), 3.8), constrained_layout=True)
  reach = np.take(m.reachable, index, axis=axis)
  for ax, (name, label, unit) in zip(axs, PANELS):
    data = np.take(_field(m, name), index, axis=axis).astype(float)
    data = np.where(reach, data, np.nan)
    # colour scale clipped at the 99th percentile: a few near-singular voxels have very large FI
    vmax = float(np.nanpercentile(data, 99)) if reach.any() else None
    im = ax.imshow(data.T, origin="lower", extent=extent, cmap="viridis", aspect="equal",
                   interpolation="nearest", vmin=0, vmax=vmax)
    ax.set_xlabel(f"{AXES[plane[0]]} (mm)")
    ax.set_ylabel(f"{AXES[plane[1]]} (mm)")
    if reach.any():
      vals = data[reach]
      ax.set_title(f"{label}\n[{np.nanmin(vals):.3g}, {np.nanmax(vals):.3g}] {unit}", fontsize=10)
    else:
      ax.set_title(label, fontsize=10)
    fig.colorbar(im, ax=ax, shrink=0.8, label=f"{unit} (scale clipped at 99th percentile)")
  fig.suptitle(title or f"{m.finger}: slice {AXES[axis]} = {coord * 1000:.1f} mm "
               f"({m.num_reachable} reachable voxels, {m.voxel_size * 1000:g} mm)")
  return save_png(fig, path, dpi=110)


def hand_figure(maps: dict, path, *, field: str = "ftm", max_points: int = 20000,
                 title: str | None = None, extra=None, columns: int = 3) -> Path:
  """Fig. 6-style 3D views: one panel per finger (so that no finger hides another), each finger's
  reachable voxels coloured by a field on one colour scale shared by every panel, one colour bar.

  The fields are skewed (most voxels hold near-singular or limit poses), so the scale stops at the
  99th percentile over all fingers; voxels below a tenth of it are drawn as a faint grey cloud (the
  workspace's shape) and the others coloured and growing with the field, so the good regions show
  through.

  Args:
    maps: finger name -> FtmMap, all in one hand frame.
    path: PNG to write.
    field: ``ftm`` (default), ``fi``, ``dmi``, ``jli`` or ``fi_dmi``.
    max_points: voxels drawn per finger at most (an even subsample).
    title: figure title.
    extra: optional callable ``extra(ax3d)`` drawing more (e.g. an object and contacts), called once
      per panel with its 3D axes.
    columns: panels per row at most.

  Returns:
    The path written (:func:`png_path`).
  """
  plt = _mpl()
  names = list(maps)
  ncols = max(1, min(columns, len(names)))
  nrows = max(1, -(-len(names) // ncols))
  width = 4.4 * ncols + 1.2
  fig = plt.figure(figsize=(width, 4.2 * nrows + 0.6))
  grid = fig.add_gridspec(nrows, ncols + 1, width_ratios=[1.0] * ncols + [0.05], wspace=0.02,
                          hspace=0.12, left=0.01, right=1 - 0.75 / width,
                          top=0.9 if nrows == 1 else 0.93, bottom=0.03)
  every = [_field(m, field)[m.reachable] for m in maps.values() if m.num_reachable]
  vmax = float(np.percentile(np.concatenate(every), 99)) if every else 1.0
  vmax = vmax if vmax > 0 else 1.0
  unit = "N" if field in ("ftm", "fi", "fi_dmi") else "-"
  label = {"fi_dmi": "FI x DMI", "ftm": "FtM"}.get(field, field.upper())
  sc = None
  for k, name in enumerate(names):
    m = maps[name]
    ax = fig.add_subplot(grid[k // ncols, k % ncols], projection="3d")
    pts = m.centers()[m.reachable] * 1000
    vals = _field(m, field)[m.reachable]
    if len(pts) > max_points:
      sel = np.linspace(0, len(pts) - 1, max_points).astype(int)
      pts, vals = pts[sel], vals[sel]
    low = vals < 0.1 * vmax  # the rest of the workspace, as faint context
    ax.scatter(pts[low, 0], pts[low, 1], pts[low, 2], s=1, color="0.6", alpha=0.06,
               depthshade=False, rasterized=True)
    order = np.argsort(vals[~low], kind="stable")
    hi_pts, hi_vals = pts[~low][order], vals[~low][order]
    size = 1.5 + 6.0 * np.clip(hi_vals / vmax, 0.0, 1.0)
    s = ax.scatter(hi_pts[:, 0], hi_pts[:, 1], hi_pts[:, 2], c=hi_vals, s=size, cmap="viridis",
                   vmin=0, vmax=vmax, alpha=0.75, depthshade=False, rasterized=True)
    sc = s if len(hi_vals) else sc
    if extra is not None:
      extra(ax)
    if len(pts):
      lo_, hi_ = pts.min(axis=0), pts.max(axis=0)
      mid, half = (lo_ + hi_) / 2, max(float((hi_ - lo_).max()) / 2, m.voxel_size * 1000)
      for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid):
        setter(c - half, c + half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=20, azim=-60)
    ax.set_xlabel("X (mm)", fontsize=8, labelpad=-2)
    ax.set_ylabel("Y (mm)", fontsize=8, labelpad=-2)
    ax.set_zlabel("Z (mm)", fontsize=8, labelpad=-2)
    ax.tick_params(labelsize=7, pad=-1)
    full = _field(m, field)[m.reachable]
    top = f", {label} max {float(full.max()):.3g} {unit}" if full.size else ""
    ax.set_title(f"{name}: {m.num_reachable:,} voxels{top}", fontsize=10, pad=0)
  cax = fig.add_subplot(grid[:, ncols])
  if sc is not None:
    over = "over all fingers" if len(names) > 1 else "of its voxels"
    fig.colorbar(sc, cax=cax, extend="max",
                 label=f"{label} ({unit}; scale clipped at the 99th percentile {over})")
  else:
    cax.axis("off")
  default = (f"{label} over every finger's workspace (hand frame, one panel per finger)"
             if len(names) > 1 else f"{label} over the workspace (hand frame)")
  fig.suptitle(title or default, fontsize=12)
  return save_png(fig, path, dpi=110)
