"""The 3D viewer (ftm_jax.io.view): level of detail, the hand's geometry, the figure's values, and
the page in a real browser (headless Chromium through selenium, browser_testlib): no console errors,
a drawn canvas, and the controls a user clicks (a finger's checkbox, the metric, the threshold, the
slice) change what is drawn, by the same rule as the Python side."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("plotly")

import browser_testlib as bt  # noqa: E402

from ftm_jax.errors import FtmError  # noqa: E402
from ftm_jax.io import view as V  # noqa: E402
from ftm_jax.maps import load_map  # noqa: E402


@pytest.fixture(scope="module")
def hand():
  from ftm_jax.hand.model import load_hand
  return load_hand("shadow")


# ------------------------------------------------------------------------------ level of detail

def test_parse_lod():
  assert [V.parse_lod(x) for x in ("auto", "full", "surface", "3", 2)] == ["auto", "full",
                                                                           "surface", 3, 2]
  for bad in ("1", "0", 1, "fast", "-2", 2.5, True, None):
    with pytest.raises(FtmError, match="lod"):
      V.parse_lod(bad)


def test_surface_mask_of_a_box():
  keep = np.zeros((9, 9, 9), bool)
  keep[1:8, 1:8, 1:8] = True
  s = V.surface_mask(keep)
  assert s.sum() == 7 ** 3 - 5 ** 3 and not s[2:7, 2:7, 2:7].any() and s[1, 4, 4]
  edge = np.ones((3, 3, 3), bool)  # touching the grid's faces: off-grid counts as outside
  assert V.surface_mask(edge).sum() == 26


def test_lod_voxels(toy_maps):
  m = toy_maps()["index"]
  full, k = V.lod_voxels(m, "full")
  assert k == 1 and np.array_equal(full, m.reachable)
  surf, _ = V.lod_voxels(m, "surface")
  assert 0 < surf.sum() < m.num_reachable and not (surf & ~m.reachable).any()
  s2, k = V.lod_voxels(m, 2)
  idx = np.argwhere(s2)
  assert k == 2 and np.all(idx % 2 == 0) and s2.sum() == (m.reachable[::2, ::2, ::2]).sum()
  assert V.resolve_lod(toy_maps(), "auto") == "full"
  assert V.lod_for_count(V.AUTO_FULL_LIMIT + 1, "auto") == V.AUTO_ABOVE_LIMIT
  with pytest.raises(FtmError, match="resolve"):
    V.lod_voxels(m, "auto")


def test_drawn_is_the_visible_surface_of_what_is_shown(toy_maps):
  m = toy_maps()["index"]
  clouds, fields = V.map_clouds({"index": m}, "full")
  c, ftm = clouds[0], fields[0]
  drawn = V.drawn_mask(c, ftm)
  want = V.surface_mask(m.reachable)[m.reachable]  # clouds are in the arrays' C order
  assert np.array_equal(drawn, want)
  # a cut keeps x <= plane: the voxels at the plane become visible (the cut face) and are drawn
  x = c.xyz[:, 0]
  plane = float(np.median(x))
  cut = V.drawn_mask(c, ftm, cut=("x", plane, "below"))
  face = np.abs(x - plane) <= c.step / 2
  assert cut[face & (x <= plane + 1e-6)].all() and not cut[x > plane + 1e-6].any()
  layer = V.drawn_mask(c, ftm, cut=(0, plane, "layer"))
  assert np.array_equal(layer, face), "one layer: every voxel of it is drawn"
  t = float(np.percentile(c.data[:, ftm.column], 60))
  thr = V.drawn_mask(c, ftm, threshold=t)
  assert thr.any() and np.all(c.data[thr, ftm.column] >= t)
  with pytest.raises(FtmError, match="cut mode"):
    V.drawn_mask(c, ftm, cut=("z", 0.0, "inside"))


# --------------------------------------------------------------------------------------- hand

@pytest.mark.parametrize("kind,size,extent", [
    ("sphere", (0.01, 0, 0), (0.01, 0.01, 0.01)),
    ("capsule", (0.01, 0.02, 0), (0.01, 0.01, 0.03)),
    ("cylinder", (0.01, 0.02, 0), (0.01, 0.01, 0.02)),
    ("box", (0.01, 0.02, 0.03), (0.01, 0.02, 0.03)),
    ("ellipsoid", (0.01, 0.02, 0.03), (0.01, 0.02, 0.03))])
def test_primitive_meshes_span_their_geom(kind, size, extent):
  v, f = V.primitive_mesh(kind, size)
  assert f.min() >= 0 and f.max() < len(v) and f.shape[1] == 3
  np.testing.assert_allclose(np.abs(v).max(axis=0), extent, rtol=1e-9, atol=1e-12)
  if kind in ("sphere", "capsule"):  # every vertex at distance r from the axis segment
    r, h = size[0], size[1] if kind == "capsule" else 0.0
    seg = np.stack([np.zeros(len(v)), np.zeros(len(v)), np.clip(v[:, 2], -h, h)], 1)
    np.testing.assert_allclose(np.linalg.norm(v - seg, axis=1), r, rtol=1e-9)


def test_hand_geometry_is_in_the_hand_frame():
  """Menagerie's hand has a hand frame unlike its world frame: each fingertip (hand frame, MuJoCo C
  kinematics) lies within a few mm of the drawn geoms."""
  from ftm_jax.hand.model import load_hand
  from ftm_jax.hand.mujoco_c import mujoco_kinematics
  spec = Path(__file__).resolve().parents[2] / "assets/examples/menagerie_shadow_hand.toml"
  try:
    hand = load_hand(spec)
  except FtmError as e:
    pytest.skip(f"Menagerie fixture missing: {e}")
  assert not np.allclose(hand.frame_rotation, np.eye(3))
  q = {n: 0.3 * (hand.finger(n).q_min + hand.finger(n).q_max) for n in hand.fingers}
  verts, faces = V.hand_geometry(hand, q)
  assert len(faces) > 0
  tips = mujoco_kinematics(hand, q)
  for n, (tip, _, _) in tips.items():
    gap = np.linalg.norm(verts - tip, axis=1).min()
    assert gap < 0.006, f"{n}: tip {gap * 1000:.1f} mm from the nearest drawn vertex"


def test_resolve_pose(toy_maps, hand):
  maps = toy_maps()
  best = V.resolve_pose(maps, hand, "best")
  for n, m in maps.items():
    k = np.unravel_index(np.argmax(np.where(m.reachable, m.ftm, -1)), m.shape)
    np.testing.assert_array_equal(best[n], m.q[k])
  assert V.resolve_pose(maps, hand, "qpos0") == {}
  with pytest.raises(FtmError, match="pose"):
    V.resolve_pose(maps, hand, "sideways")
  with pytest.raises(FtmError, match="joints"):
    V.resolve_pose(maps, hand, {"index": [0.1, 0.2]})
  wrong = dict(maps, index=replace(maps["index"], joint_names=("a", "b", "c", "d")))
  with pytest.raises(FtmError, match="joints"):
    V.resolve_pose(wrong, hand, "best")


# ----------------------------------------------------------------------------- figure, page

def test_figure_holds_the_maps_values(toy_maps, hand):
  maps = toy_maps()
  fig = V.view(maps, hand=hand)
  names = [t.name for t in fig.data]
  assert names[:2] == ["index", "thumb"] and names[2].startswith("hand") and len(fig.data) == 4
  clouds, fields = V.map_clouds(maps, "full")
  for trace, c, m in zip(fig.data[:2], clouds, maps.values()):
    drawn = V.drawn_mask(c, fields[0])
    assert len(trace.x) == drawn.sum() > 0
    # a voxel's hover row is the map's values at the voxel under the marker
    i = len(trace.x) // 2
    point = np.array([trace.x[i], trace.y[i], trace.z[i]]) / 1000.0
    idx, inside = m.voxel_of(point)
    assert inside and m.reachable[tuple(idx)]
    row = np.asarray(trace.customdata[i])
    want = [m.fi, m.dmi, m.jli, m.ftm, m.radius]
    np.testing.assert_allclose(row[:5], [a[tuple(idx)] for a in want], rtol=1e-6)
    np.testing.assert_allclose(row[5:14], m.peak_forces[tuple(idx)], rtol=1e-6)
    np.testing.assert_allclose(row[14:], m.q[tuple(idx)], rtol=1e-6)
    np.testing.assert_allclose(trace.marker.color[i], m.ftm[tuple(idx)], rtol=1e-6)
    for j in m.joint_names:
      assert j in trace.hovertemplate
    assert "peak forces" in trace.hovertemplate
  menu = fig.layout.updatemenus[0]
  assert [b.label for b in menu.buttons] == [f.title for f in fields]
  fi = np.concatenate([np.asarray(a) for a in menu.buttons[1].args[0]["marker.color"]])
  assert len(fi) == sum(len(t.x) for t in fig.data[:2])
  thr = V.view(maps, threshold=float(np.percentile(maps["index"].ftm[maps["index"].reachable], 80)))
  assert len(thr.data[0].x) < len(fig.data[0].x) and not thr.layout.updatemenus
  z = float(np.median(clouds[0].xyz[:, 2]))
  cut = V.view(maps, cut=("z", z, "layer"))
  assert len(cut.data[0].z) > 0 and np.all(np.abs(np.asarray(cut.data[0].z) - z) <= 2.0)


def test_the_package_face_offers_view(toy_maps):
  """``ftm_jax.view`` (the notebook entry point) is this module's view, returning a figure."""
  import ftm_jax
  import plotly.graph_objects as go
  assert ftm_jax.view is V.view and "view" in dir(ftm_jax)
  fig = ftm_jax.view(toy_maps()["index"])
  assert isinstance(fig, go.Figure) and fig.data[0].name == "index"


def test_view_errors(toy_maps, tmp_path):
  maps = toy_maps()
  with pytest.raises(FtmError, match="metric"):
    V.view(maps, metric="speed")
  with pytest.raises(FtmError, match="expected an FtmMap"):
    V.view({})
  page = tmp_path / "p.html"
  V.view(maps["index"], page)
  before = page.read_bytes()
  with pytest.raises(FtmError, match="exists"):
    V.view(maps, page)
  assert page.read_bytes() == before
  V.view(maps, page, overwrite=True)
  assert page.read_bytes() != before
  with pytest.raises(FtmError, match="directory"):
    V.view(maps, tmp_path)
  (tmp_path / "file").write_text("x")
  with pytest.raises(FtmError, match="cannot write"):
    V.view(maps, tmp_path / "file" / "p.html")
  assert not list(tmp_path.glob("**/*.part"))


def test_page_is_self_contained(toy_maps, hand, tmp_path):
  page = tmp_path / "maps.html"
  V.view(toy_maps(), page, hand=hand)
  text = page.read_text()
  assert "<script src" not in text and "<link" not in text, "nothing loaded from elsewhere"
  assert "plotly.js v" in text and "ftmViewer.mount" in text
  assert text.count("<script") == text.count("</script>")


# ------------------------------------------------------------------------------ in a browser

def _plot(driver):
  from selenium.webdriver.common.by import By
  return driver.find_element(By.CSS_SELECTOR, "#ftm-view .ftm-plot")


def _js(driver, expr):
  return driver.execute_script(f"var v = window.ftmViewers['ftm-view']; return {expr};")


def _saved_and_loaded(maps, tmp_path, dtype):
  for m in maps.values():
    m.save(tmp_path / f"{m.finger}.npz")
  out = {n: load_map(tmp_path / f"{n}.npz") for n in maps}
  assert all(m.ftm.dtype == dtype and m.q.dtype == dtype for m in out.values())
  return out


def _loaded_and_drawn(browser, maps, page):
  bt.open_page(browser, page)
  assert bt.severe(browser) == []
  img = bt.pixels(_plot(browser))
  bt.assert_drawn(img, "the viewer")
  clouds, fields = V.map_clouds(maps, "full")
  assert _js(browser, "v.drawn()") == [int(V.drawn_mask(c, fields[0]).sum()) for c in clouds]
  return img, clouds, fields


def test_float64_maps_render_and_the_legend_toggles(browser, toy_maps, tmp_path, x64):
  """Maps saved in float64 (as under jax_enable_x64) load with no console error and draw; a click
  on a finger's legend entry hides it and unticks its checkbox."""
  from selenium.webdriver.common.by import By
  maps = _saved_and_loaded(toy_maps(np.float64), tmp_path, np.float64)
  page = tmp_path / "maps.html"
  V.view(maps, page)
  _loaded_and_drawn(browser, maps, page)
  box = browser.find_element(By.CSS_SELECTOR, "#ftm-view input[data-name='index']")
  entries = browser.find_elements(By.CSS_SELECTOR, "#ftm-view .legend .traces")
  assert len(entries) >= 2 and box.is_selected()
  n = bt.updates(browser)
  entries[0].click()
  bt.settled(browser, "ftm-view", n)
  assert not box.is_selected() and _js(browser, "v.shown()")[0] == 0
  assert bt.severe(browser) == []


def test_page_draws_and_its_controls_change_the_picture(browser, toy_maps, hand, tmp_path):
  """float32 maps (saved and loaded) load with no console error and draw, with the hand; clicking
  a finger's checkbox, choosing another metric, typing a threshold and choosing and moving a slice
  each change the picture, and the voxels shown and drawn are the ones Python selects."""
  from selenium.webdriver.common.by import By
  from selenium.webdriver.support.ui import Select
  maps = _saved_and_loaded(toy_maps(np.float32), tmp_path, np.float32)
  page = tmp_path / "maps.html"
  V.view(maps, page, hand=hand)
  start, clouds, fields = _loaded_and_drawn(browser, maps, page)
  plot = _plot(browser)

  # hide the thumb by clicking its checkbox
  n = bt.updates(browser)
  browser.find_element(By.CSS_SELECTOR, "#ftm-view input[data-name='thumb']").click()
  bt.settled(browser, "ftm-view", n)
  no_thumb = bt.pixels(plot)
  assert bt.changed_fraction(start, no_thumb) > 0.01, "hiding a finger changed nothing"
  assert _js(browser, "v.shown()")[1] == 0
  assert _js(browser, "v.gd.data[1].visible") is False

  # colour by FI instead of FtM
  n = bt.updates(browser)
  Select(browser.find_element(By.CSS_SELECTOR, "#ftm-view select.ftm-field")).select_by_value("fi")
  bt.settled(browser, "ftm-view", n)
  by_fi = bt.pixels(plot)
  assert bt.changed_fraction(no_thumb, by_fi) > 0.01, "changing the metric changed nothing"
  assert _js(browser, "v.gd.layout.coloraxis.colorbar.title.text.split('<br>')[0]") == "FI (N)"

  # a threshold typed in the box: the voxels shown are those with FI >= it
  t = float(np.percentile(maps["index"].fi[maps["index"].reachable], 70))
  n = bt.updates(browser)
  box = browser.find_element(By.CSS_SELECTOR, "#ftm-view input.ftm-threshold-value")
  box.clear()
  box.send_keys(f"{t:.6g}\n")
  bt.settled(browser, "ftm-view", n)
  fi = fields[1]
  want = [int(V.shown_mask(c, fi, float(f"{t:.6g}")).sum()) for c in clouds]
  assert _js(browser, "v.shown()")[0] == want[0]
  assert bt.changed_fraction(by_fi, bt.pixels(plot)) > 0.005

  # a slice: one layer across Z, moved (the slider) to the middle of the index finger's voxels
  n = bt.updates(browser)
  Select(browser.find_element(By.CSS_SELECTOR, "#ftm-view select.ftm-slice-axis")
         ).select_by_value("2")
  bt.settled(browser, "ftm-view", n)
  n = bt.updates(browser)
  z = float(np.median(clouds[0].xyz[:, 2]))
  browser.execute_script("var r = document.querySelector('#ftm-view input.ftm-slice-pos'); "
                         "r.value = arguments[0]; r.dispatchEvent(new Event('input'));", z)
  bt.settled(browser, "ftm-view", n)
  pos = _js(browser, "v.state.pos")
  assert abs(pos - z) <= clouds[0].step, "the slider moved the plane"
  cut = [int(V.drawn_mask(c, fi, float(f"{t:.6g}"), cut=(2, pos, "layer")).sum()) for c in clouds]
  assert _js(browser, "v.drawn()")[0] == cut[0] > 0
  assert _js(browser, "v.gd.data[v.gd.data.length - 1].visible") is True, "the plane is drawn"
  assert bt.severe(browser) == []


def test_hover_shows_metrics_peak_forces_and_joint_angles(browser, toy_maps, tmp_path):
  """The mouse over the middle of the picture (full of voxels) raises a label with the voxel's
  metrics, peak forces and stored joint angles."""
  from selenium.webdriver.common.action_chains import ActionChains
  page = tmp_path / "maps.html"
  V.view({"index": toy_maps()["index"]}, page)
  bt.open_page(browser, page)
  plot = _plot(browser)
  text = None
  for k in range(12):
    ActionChains(browser).move_to_element_with_offset(plot, -10 + 3 * k, 5 + 2 * k).perform()
    try:
      text = bt.wait_for(browser, "var h = document.querySelector('.hovertext'); "
                                  "return h && h.textContent;", timeout=3.0)
      break
    except AssertionError:
      continue
  assert text, "no hover label appeared"
  for word in ("index", "FtM", "FI", "DMI", "JLI", "peak forces", "d9", "stored q", "FFJ1"):
    assert word in text, f"{word!r} missing from the hover label {text!r}"
