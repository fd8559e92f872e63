"""Two designs compared (ftm_jax.io.compare): statistics against numpy, voxel matching across
offset grids, the common DMI scale, and the report page in a real browser (browser_testlib)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("plotly")

import browser_testlib as bt  # noqa: E402

from ftm_jax.errors import FtmError  # noqa: E402
from ftm_jax.io import compare as C  # noqa: E402
from ftm_jax.maps import Grid  # noqa: E402


def _shifted(m, shift):
  """The same voxels on a grid whose origin is ``shift`` voxels lower (arrays padded in front)."""
  pad = [(s, 0) for s in shift]
  arr = lambda a: np.pad(a, pad + [(0, 0)] * (a.ndim - 3))
  g = m.grid
  grid = Grid(np.asarray(g.origin) - np.asarray(shift) * g.voxel_size, g.voxel_size,
              tuple(n + s for n, s in zip(g.shape, shift)))
  return replace(m, grid=grid, **{k: arr(getattr(m, k)) for k in
                                  ("reachable", "q", "fi", "dmi", "jli", "ftm", "radius",
                                   "peak_forces", "counts")})


def test_finger_statistics(toy_maps):
  m = toy_maps()["index"]
  s = C.finger_statistics(m)
  ftm = m.ftm[m.reachable].astype(np.float64)
  assert s["voxels"] == m.num_reachable
  assert s["volume_cm3"] == pytest.approx(m.num_reachable * 0.004 ** 3 * 1e6)
  assert s["ftm_mean"] == pytest.approx(ftm.mean())
  for p in C.PERCENTILES:
    assert s[f"ftm_p{p}"] == pytest.approx(np.percentile(ftm, p))
  assert (s["fi_min"], s["fi_max"]) == pytest.approx((m.fi[m.reachable].min(),
                                                      m.fi[m.reachable].max()))
  half = C.finger_statistics(m, r_ref=2 * m.r_max)  # twice the reference: DMI and FtM halve
  assert half["ftm_mean"] == pytest.approx(s["ftm_mean"] / 2)
  assert half["dmi_max"] == pytest.approx(s["dmi_max"] / 2) and half["fi_max"] == s["fi_max"]


def test_difference_matches_voxels_across_offset_grids(toy_maps):
  a = toy_maps()["index"]
  b = _shifted(a, (3, 0, 5))
  r = b.reachable.copy()
  k = tuple(np.argwhere(r)[:40].T)
  r[k] = False  # B misses 40 of A's voxels
  b = replace(b, reachable=r, ftm=np.where(r, b.ftm + 1.0, 0).astype(np.float32))
  d = C.difference(a, b)
  assert len(d.ijk) == a.num_reachable - 40 and d.only_a == 40 and d.only_b == 0
  np.testing.assert_allclose(d.delta("ftm"), 1.0, rtol=1e-5)
  np.testing.assert_allclose(d.a["ftm"], a.ftm[tuple(d.ijk.T)], rtol=1e-6)
  assert np.all(d.delta("fi") == 0)
  stats = C.compare_maps({"index": a}, {"index": b})["index"]
  assert stats["common"]["voxels"] == len(d.ijk) and stats["common"]["b_higher"] == 1.0
  assert stats["common"]["dftm_p50"] == pytest.approx(1.0, rel=1e-5)


def test_difference_puts_dmi_on_one_scale(toy_maps):
  a = toy_maps()["index"]
  b = replace(a, r_max=2 * a.r_max, dmi=a.dmi, ftm=a.ftm)  # same values on a doubled R_max
  d = C.difference(a, b)
  assert d.r_ref == 2 * a.r_max
  np.testing.assert_allclose(d.b["ftm"], 2 * d.a["ftm"], rtol=1e-6)  # B's DMI is twice A's there
  assert "R_ref" in C.compare_maps({"index": a}, {"index": b})["index"]["note"]


def test_grids_that_cannot_be_matched(toy_maps):
  a = toy_maps()["index"]
  g = a.grid
  half = replace(a, grid=Grid(np.asarray(g.origin) + 0.5 * g.voxel_size, g.voxel_size, g.shape))
  with pytest.raises(FtmError, match="fraction of a voxel"):
    C.difference(a, half)
  coarse = replace(a, grid=Grid(g.origin, 2 * g.voxel_size, g.shape))
  with pytest.raises(FtmError, match="voxel sizes differ"):
    C.difference(a, coarse)
  with pytest.raises(FtmError, match="cannot compare finger"):
    C.difference(a, toy_maps()["thumb"])
  stats = C.compare_maps({"index": a}, {"index": coarse})
  assert stats["index"]["common"] is None and "voxel sizes" in stats["index"]["note"]


def test_fingers_in_one_set_only(toy_maps):
  maps = toy_maps()
  stats = C.compare_maps(maps, {"index": maps["index"]})
  assert list(stats) == ["index", "thumb"]
  assert stats["thumb"]["b"] is None and stats["thumb"]["note"] == "only in A"
  assert stats["index"]["common"]["voxels"] == maps["index"].num_reachable
  assert stats["index"]["common"]["dftm_mean"] == 0.0
  with pytest.raises(FtmError, match="no finger in common"):
    C.compare_maps({"index": maps["index"]}, {"thumb": maps["thumb"]})


def test_report_page_in_a_browser(browser, toy_maps, tmp_path):
  """The report loads with no console error; its histograms and the difference viewer are drawn;
  the statistics table holds both designs' numbers; metric switching in the viewer redraws."""
  from selenium.webdriver.common.by import By
  from selenium.webdriver.support.ui import Select
  from ftm_jax.hand.model import load_hand
  a = toy_maps()
  b = {n: replace(m, fi=(m.fi * 1.2).astype(np.float32), ftm=(m.ftm * 1.2).astype(np.float32))
       for n, m in a.items()}
  page = tmp_path / "report.html"
  stats = C.report(a, b, page, labels=("paper", "stronger"), hand=load_hand("shadow"))
  text = page.read_text()
  assert "<script src" not in text
  for n in ("index", "thumb"):
    for side in ("a", "b"):  # each cell: A's value over B's
      assert f"<div>{stats[n][side]['ftm_mean']:,.3g}</div>" in text
    assert stats[n]["common"]["b_higher"] > 0.9
    assert f"{stats[n]['common']['b_higher'] * 100:.1f} % / " in text
  with pytest.raises(FtmError, match="exists"):
    C.report(a, b, page)
  bt.open_page(browser, page, "ftm-diff")
  bt.wait_for(browser, "return document.getElementById('ftm-histograms').dataset.ready;")
  assert bt.severe(browser) == []
  hist = bt.pixels(browser.find_element(By.ID, "ftm-histograms"))
  bt.assert_drawn(hist, "the histograms")
  plot = browser.find_element(By.CSS_SELECTOR, "#ftm-diff .ftm-plot")
  before = bt.pixels(plot)
  bt.assert_drawn(before, "the difference viewer")
  n = bt.updates(browser, "ftm-diff")
  select = browser.find_element(By.CSS_SELECTOR, "#ftm-diff select.ftm-field")
  Select(select).select_by_value("djli")
  bt.settled(browser, "ftm-diff", n)
  assert bt.changed_fraction(before, bt.pixels(plot)) > 0.01
  assert bt.severe(browser) == []
