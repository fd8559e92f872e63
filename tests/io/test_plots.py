"""Figures of FtM maps (paper Figs. 5 and 6): files written, PNG headers, the default slice."""

from __future__ import annotations

import struct

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from ftm_jax.io import plots  # noqa: E402

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
DPI = 110  # plots.py saves at dpi=110


def png_size(path):
  """(width, height) from the IHDR chunk, after checking the PNG signature."""
  data = path.read_bytes()
  assert data[:8] == PNG_SIGNATURE, f"{path} is not a PNG"
  assert data[12:16] == b"IHDR"
  return struct.unpack(">II", data[16:24])


def test_default_slice_is_the_fullest_layer_of_the_thinnest_axis(small_maps):
  for m in small_maps.values():
    r = m.reachable
    extent = []
    for ax in range(3):
      occupied = [np.count_nonzero(np.take(r, i, axis=ax)) > 0 for i in range(r.shape[ax])]
      extent.append(sum(occupied))
    axis, index = plots.default_slice(m)
    assert extent[axis] == min(extent), f"{m.finger}: axis {axis} is not the thinnest {extent}"
    layers = [np.count_nonzero(np.take(r, i, axis=axis)) for i in range(r.shape[axis])]
    assert layers[index] == max(layers) > 0, \
        f"{m.finger}: layer {index} has {layers[index]} reachable voxels, the fullest {max(layers)}"


def test_default_slice_follows_the_voxels():
  """On a synthetic mask: thinnest axis 1 (3 occupied layers), fullest layer 4 of it."""
  reach = np.zeros((8, 9, 10), bool)
  reach[1:7, 3:6, 2:9] = True
  reach[1:7, 4, 0:10] = True  # layer y=4 is the fullest
  m = _fake_map(reach)
  assert plots.default_slice(m) == (1, 4)


def _fake_map(reach):
  from ftm_jax.maps import FtmMap, Grid
  rng = np.random.default_rng(0)
  z = lambda *s: np.where(reach.reshape(reach.shape + (1,) * len(s)),
                          rng.random(reach.shape + s), 0).astype(np.float32)
  return FtmMap(finger="toy", joint_names=("a", "b"), grid=Grid(np.zeros(3), 0.002, reach.shape),
                reachable=reach, q=z(2), fi=z(), dmi=z(), jli=z(), ftm=z(), radius=z(),
                peak_forces=z(3), counts=reach.astype(np.int32), r_max=1.0,
                directions=np.eye(3), weights=np.ones(3))


def test_slice_figure_writes_a_png(small_maps, tmp_path):
  m = small_maps["index"]
  out = plots.slice_figure(m, tmp_path / "sub" / "index.png")
  assert out == tmp_path / "sub" / "index.png" and out.is_file()
  w, h = png_size(out)
  assert (w, h) == (int(4.0 * len(plots.PANELS) * DPI), int(3.8 * DPI)), \
      "five panels of 4 x 3.8 inches at 110 dpi"
  assert out.stat().st_size > 50_000, f"only {out.stat().st_size} bytes: an empty figure?"


def test_slice_figure_of_an_empty_layer(small_maps, tmp_path):
  """A layer with no reachable voxel (the grid's margin) still draws."""
  m = small_maps["index"]
  assert not m.reachable[:, :, 0].any()
  out = plots.slice_figure(m, tmp_path / "edge.png", axis=2, index=0, title="margin")
  assert png_size(out) == (int(4.0 * len(plots.PANELS) * DPI), int(3.8 * DPI))
  assert out.stat().st_size > 10_000


def panels_size(n, columns=3):
  """hand_figure's PNG size for n panels: 4.4 x 4.2 inches a panel, 1.2 inches for the colour bar
  and 0.6 for the title, at 110 dpi."""
  cols, rows = min(columns, n), -(-n // columns)
  return int(round((4.4 * cols + 1.2) * DPI)), int(round((4.2 * rows + 0.6) * DPI))


def test_hand_figure_writes_a_png(small_maps, tmp_path, monkeypatch):
  """One panel per finger (two rows of three for five fingers), each with its title."""
  import matplotlib.pyplot as plt
  seen = []
  real = plt.Figure.savefig

  def keep(fig, *a, **k):  # read the panels' titles as the figure is saved
    seen.extend(ax.get_title() for ax in fig.axes if ax.name == "3d")
    return real(fig, *a, **k)

  monkeypatch.setattr(plt.Figure, "savefig", keep)
  out = plots.hand_figure(small_maps, tmp_path / "hand.png")
  assert out.is_file()
  assert png_size(out) == panels_size(5), "2 x 3 panels of 4.4 x 4.2 inches at 110 dpi"
  assert out.stat().st_size > 100_000, f"only {out.stat().st_size} bytes for five fingers"
  assert [t.split(":")[0] for t in seen] == list(small_maps), "one titled panel per finger"
  for t, m in zip(seen, small_maps.values()):
    assert f"{m.num_reachable:,} voxels" in t


def test_hand_figure_options(small_maps, tmp_path):
  """Another field (FI x DMI, Fig. 5 IV), a subsample, and the ``extra`` drawing hook."""
  called = []
  out = plots.hand_figure({"index": small_maps["index"]}, tmp_path / "fd.png", field="fi_dmi",
                          max_points=500, extra=called.append)
  assert png_size(out) == panels_size(1) and out.stat().st_size > 30_000
  assert len(called) == 1, "extra(ax) is called once per panel with its 3D axes"
