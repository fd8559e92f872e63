"""Size and load time of the viewer page (``ftm-jax view``) for saved maps, per level of detail, in
headless Chromium; optionally the README's screenshots.

    python -m benchmarks.view_page --maps out/shadow2mm [--lods full,surface,2,4] [--loads 3]
    python -m benchmarks.view_page --maps out/shadow2mm --screenshots docs/figures \
        --compare-with out/design_b

For each level of detail: the page is written (the time to build it is recorded), its size, the
voxels it holds and draws; then it is loaded ``--loads`` times, each in a fresh headless Chromium
(Debian's chromium + chromedriver through selenium, a new profile each time, software WebGL:
SwiftShader), recording the time from navigation start to the viewer's first drawn frame (the
viewer's ``firstRenderMs``, measured after two animation frames), the page's own milestones
(DOMContentLoaded, script start, data decoded, plot made), the JS heap, and two interactions: a
threshold change (typed value -> redrawn) and turning the camera (ms per drawn frame over 10 steps).
Writes ``benchmarks/results/view-page.json`` (not a row of the README's benchmark table: it has no
``cases``), with the machine, versions and load average. Not run by ``python -m benchmarks all``: it
needs maps and a browser.

With ``--screenshots DIR`` it instead writes the README's pictures: ``viewer.png`` (the full page of
the maps, three fingers cut at the slider's step next to Y = 0, a voxel's hover label) and ``compare.png`` (the report of
``--maps`` against ``--compare-with``, voxels whose FtM changed by at least 0.5 N).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import (RESULTS_DIR, load_average, machine_info, source_info, utc_now,
                               versions)

CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"
FLAGS = ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--use-angle=swiftshader",
         "--enable-unsafe-swiftshader", "--hide-scrollbars", "--force-device-scale-factor=1",
         "--disable-gpu-shader-disk-cache")
READY = ("var v = window.ftmViewers && window.ftmViewers[arguments[0]]; "
         "return v ? v.firstRenderMs : null;")
TWO_FRAMES = ("var done = arguments[arguments.length - 1]; requestAnimationFrame(function () { "
              "requestAnimationFrame(function () { done(performance.now()); }); });")


def browser(width: int = 1400, height: int = 900, profile: str | None = None):
  """A fresh headless Chromium (its own profile directory) driven by selenium."""
  from selenium import webdriver
  from selenium.webdriver.chrome.options import Options
  from selenium.webdriver.chrome.service import Service
  opts = Options()
  opts.binary_location = CHROMIUM
  for f in FLAGS + (f"--window-size={width},{height}",):
    opts.add_argument(f)
  if profile:
    opts.add_argument(f"--user-data-dir={profile}")
  opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
  d = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
  d.set_window_size(width, height)
  d.set_script_timeout(600)
  return d


def wait(driver, script, *args, timeout=600.0):
  t0 = time.perf_counter()
  while time.perf_counter() - t0 < timeout:
    v = driver.execute_script(script, *args)
    if v:
      return v
    time.sleep(0.05)
  raise TimeoutError(script)


def measure_load(page: Path, viewer: str = "ftm-view") -> dict:
  """One load of a page in a fresh browser: milestones, heap, a threshold change, camera frames."""
  with tempfile.TemporaryDirectory(prefix="ftm-view-bench-") as prof:
    d = browser(profile=prof)
    try:
      d.get(page.resolve().as_uri())
      first = wait(d, READY, viewer)
      marks = d.execute_script(
          "var out = {}; performance.getEntriesByType('mark').forEach(function (m) { "
          "out[m.name] = m.startTime; }); var t = performance.timing; "
          "out.domContentLoaded = t.domContentLoadedEventEnd - t.navigationStart; "
          "out.heap = performance.memory ? performance.memory.usedJSHeapSize : null; return out;")
      drawn = d.execute_script(f"return window.ftmViewers[{viewer!r}].drawn();")
      # a threshold typed in the box (the median of the metric), until redrawn
      n = d.execute_script(f"return window.ftmViewers[{viewer!r}].updates;")
      t0 = d.execute_script("return performance.now();")
      d.execute_script(
          "var root = document.getElementById(arguments[0]); var q = JSON.parse(root.querySelector("
          "'script.ftm-config').textContent).fields[0].quantiles; var box = root.querySelector("
          "'input.ftm-threshold-value'); box.value = q[100]; "
          "box.dispatchEvent(new Event('change'));",
          viewer)
      wait(d, f"return window.ftmViewers[{viewer!r}].updates > {n};")
      t1 = d.execute_async_script(TWO_FRAMES)
      drawn_thr = d.execute_script(f"return window.ftmViewers[{viewer!r}].drawn();")
      # back to no threshold, then turn the camera 10 steps, each drawn
      d.execute_script(
          "var box = document.getElementById(arguments[0])"
          ".querySelector('input.ftm-threshold-value');"
          " box.value = 0; box.dispatchEvent(new Event('change'));", viewer)
      wait(d, f"return window.ftmViewers[{viewer!r}].updates > {n + 1};")
      d.execute_async_script(TWO_FRAMES)
      frames = d.execute_async_script(
          "var done = arguments[arguments.length - 1], gd = window.ftmViewers[arguments[0]].gd; "
          "var t0 = performance.now(), k = 0; function step() { if (k === 10) { "
          "done((performance.now() - t0) / 10); return; } var a = 0.3 * (++k); "
          "Plotly.relayout(gd, {'scene.camera.eye': {x: -1.7 * Math.cos(a), y: -1.7 * Math.sin(a), "
          "z: 0.85}}).then(function () { requestAnimationFrame(function () { "
          "requestAnimationFrame(step); }); }); } step();", viewer)
      errors = [e["message"] for e in d.get_log("browser") if e["level"] == "SEVERE"]
    finally:
      d.quit()
  return {"first_render_ms": first, "dom_content_loaded_ms": marks.get("domContentLoaded"),
          "script_start_ms": marks.get("ftm-start"), "data_decoded_ms": marks.get("ftm-decoded"),
          "plot_made_ms": marks.get("ftm-plotted"), "js_heap_bytes": marks.get("heap"),
          "drawn_voxels": sum(drawn), "threshold_update_ms": t1 - t0,
          "drawn_voxels_at_median_threshold": sum(drawn_thr), "camera_frame_ms": frames,
          "console_errors": errors}


def chromium_version() -> str | None:
  try:
    return subprocess.run([CHROMIUM, "--version"], capture_output=True, text=True,
                          timeout=30).stdout.strip()
  except (OSError, subprocess.SubprocessError):
    return None


def summary(values) -> dict:
  values = [v for v in values if v is not None]
  return {"median": statistics.median(values), "min": min(values), "max": max(values),
          "all": values} if values else {}


def run(args) -> dict:
  """Write the pages, load each ``args.loads`` times, return the result document."""
  import importlib.metadata as md

  from ftm_jax.cli.common import hand_for
  from ftm_jax.io import view as V
  from ftm_jax.maps.ftm_map import load_maps

  maps = load_maps(args.maps)
  hand = hand_for(next(iter(maps.values())), Path(args.maps))
  maps = {n: maps[n] for n in hand.fingers if n in maps}
  total = sum(m.num_reachable for m in maps.values())
  load_start = load_average()
  pages = []
  with tempfile.TemporaryDirectory(prefix="ftm-view-pages-") as tmp:
    for lod in args.lods.split(","):
      lod = V.parse_lod(lod)
      page = Path(tmp) / f"view-{lod}.html"
      t0 = time.perf_counter()
      V.view(maps, page, lod=lod, hand=hand)
      build = time.perf_counter() - t0
      held = sum(int(V.lod_voxels(m, lod)[0].sum()) for m in maps.values())
      loads = []
      for k in range(args.loads):
        loads.append(measure_load(page))
        print(f"lod {lod}: load {k + 1}/{args.loads}: first render "
              f"{loads[-1]['first_render_ms'] / 1000:.2f} s", file=sys.stderr, flush=True)
      pages.append({
          "lod": lod, "describe": V.describe_lod(lod), "file_bytes": page.stat().st_size,
          "voxels_in_page": held, "build_page_s": build,
          "drawn_voxels": loads[0]["drawn_voxels"],
          "first_render_ms": summary(l["first_render_ms"] for l in loads),
          "dom_content_loaded_ms": summary(l["dom_content_loaded_ms"] for l in loads),
          "plot_made_ms": summary(l["plot_made_ms"] for l in loads),
          "threshold_update_ms": summary(l["threshold_update_ms"] for l in loads),
          "camera_frame_ms": summary(l["camera_frame_ms"] for l in loads),
          "js_heap_bytes": summary(l["js_heap_bytes"] for l in loads),
          "loads": loads})
  vers = versions()
  for p in ("plotly", "selenium"):
    try:
      vers[p] = md.version(p)
    except md.PackageNotFoundError:
      vers[p] = None
  return {"schema": "ftm_jax-bench/1", "benchmark": "view-page", "date": utc_now(),
          "command": "python -m benchmarks.view_page " + " ".join(sys.argv[1:]),
          "machine": machine_info(), "versions": vers, "browser": chromium_version(),
          "browser_flags": list(FLAGS), "webgl": "software (SwiftShader through ANGLE)",
          "source": source_info(), "python": platform.python_version(),
          "load_average": {"start": load_start, "end": load_average()},
          "maps": {"directory": str(args.maps), "fingers": {n: m.num_reachable
                                                            for n, m in maps.items()},
                   "reachable_voxels": total, "voxel_size_m": next(iter(maps.values())).voxel_size,
                   "hand": hand.name},
          "auto_full_limit": V.AUTO_FULL_LIMIT, "auto_above_limit": V.AUTO_ABOVE_LIMIT,
          "pages": pages}


def _set(d, selector, value, event, viewer):
  """Operate one of the page's controls as a user would (a click, or a value and its event)."""
  n = d.execute_script(f"return window.ftmViewers[{viewer!r}].updates;")
  d.execute_script("var e = document.querySelector(arguments[0]); if (e.type === 'checkbox') "
                   "{ e.click(); } else { e.value = arguments[1]; "
                   "e.dispatchEvent(new Event(arguments[2])); }", selector, value, event)
  wait(d, f"return window.ftmViewers[{viewer!r}].updates > {n};")
  d.execute_async_script(TWO_FRAMES)


def _hover(d, selector, offsets, want) -> str | None:
  """Move the mouse over the plot at each offset (px from its centre) until a hover label
  containing ``want`` shows; its text."""
  from selenium.webdriver.common.action_chains import ActionChains
  from selenium.webdriver.common.by import By
  plot = d.find_element(By.CSS_SELECTOR, selector)
  for dx, dy in offsets:
    ActionChains(d).move_to_element_with_offset(plot, dx, dy).perform()
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 4:
      text = d.execute_script("var h = document.querySelector('.hovertext'); "
                              "return h && h.textContent;")
      if text and want(text):
        return text
      time.sleep(0.2)
  return None


def screenshots(args) -> list[Path]:
  """The README's viewer and comparison pictures (see the module docstring)."""
  import re

  from ftm_jax.cli.common import hand_for
  from ftm_jax.io import compare as C
  from ftm_jax.io import view as V
  from ftm_jax.maps.ftm_map import load_maps

  out = Path(args.screenshots)
  out.mkdir(parents=True, exist_ok=True)
  maps = load_maps(args.maps)
  hand = hand_for(next(iter(maps.values())), Path(args.maps))
  maps = {n: maps[n] for n in hand.fingers if n in maps}
  written = []
  with tempfile.TemporaryDirectory(prefix="ftm-view-shots-") as tmp:
    page = Path(tmp) / "view.html"
    V.view(maps, page, lod="full", hand=hand)
    d = browser(1400, 980)
    try:
      d.get(page.resolve().as_uri())
      wait(d, READY, "ftm-view")
      for finger in ("thumb", "little"):
        _set(d, f"#ftm-view input[data-name='{finger}']", None, "change", "ftm-view")
      _set(d, "#ftm-view select.ftm-slice-axis", "1", "change", "ftm-view")
      _set(d, "#ftm-view select.ftm-slice-mode", "below", "change", "ftm-view")
      _set(d, "#ftm-view input.ftm-slice-pos", "0", "input", "ftm-view")
      d.execute_script("Plotly.relayout(window.ftmViewers['ftm-view'].gd, {'scene.camera.eye': "
                       "{x: 0.55, y: 1.75, z: 0.45}});")
      d.execute_async_script(TWO_FRAMES)
      hot = lambda t: (m := re.search(r"FtM ([0-9.]+) N", t)) and float(m.group(1)) > 15
      offsets = [(dx, dy) for dy in (150, 120, 180, 90) for dx in (-60, -90, -30, -120, 0)]
      _hover(d, "#ftm-view .ftm-plot", offsets, hot)
      written.append(out / "viewer.png")
      d.save_screenshot(str(written[-1]))
    finally:
      d.quit()
    if args.compare_with:
      maps_b = load_maps(args.compare_with)
      maps_b = {n: maps_b[n] for n in hand.fingers if n in maps_b}
      report = Path(tmp) / "report.html"
      C.report(maps, maps_b, report, labels=("paper", "design B"),
               sources=(str(args.maps), str(args.compare_with)), hand=hand)
      d = browser(1400, 2350)
      try:
        d.get(report.resolve().as_uri())
        wait(d, READY, "ftm-diff")
        _set(d, "#ftm-diff input.ftm-threshold-value", "0.5", "change", "ftm-diff")
        d.execute_script("Plotly.relayout(window.ftmViewers['ftm-diff'].gd, {'scene.camera.eye': "
                         "{x: -0.9, y: -1.6, z: -0.55}});")
        d.execute_async_script(TWO_FRAMES)
        written.append(out / "compare.png")
        d.save_screenshot(str(written[-1]))
      finally:
        d.quit()
  return written


def main(argv=None) -> int:
  p = argparse.ArgumentParser(prog="python -m benchmarks.view_page", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--maps", required=True, help="directory of saved maps (the whole hand)")
  p.add_argument("--lods", default="full,surface,2,4", help="levels of detail, comma-separated")
  p.add_argument("--loads", type=int, default=3, help="loads per page (a fresh browser each)")
  p.add_argument("--out", default=str(RESULTS_DIR / "view-page.json"), help="result file")
  p.add_argument("--screenshots", default=None, metavar="DIR",
                 help="write the README's viewer.png and compare.png here instead of measuring")
  p.add_argument("--compare-with", default=None, metavar="DIR",
                 help="with --screenshots: design B's maps for compare.png")
  args = p.parse_args(argv)
  if args.screenshots:
    for path in screenshots(args):
      print(f"wrote {path}")
    return 0
  doc = run(args)
  out = Path(args.out)
  out.parent.mkdir(parents=True, exist_ok=True)
  out.write_text(json.dumps(doc, indent=1) + "\n")
  for pg in doc["pages"]:
    print(f"{str(pg['lod']):>8}: {pg['file_bytes'] / 1e6:6.1f} MB, {pg['voxels_in_page']:>7,} "
          f"voxels in the page, {pg['drawn_voxels']:>7,} drawn; first render median "
          f"{pg['first_render_ms']['median'] / 1000:.2f} s; threshold "
          f"{pg['threshold_update_ms']['median']:.0f} ms; camera frame "
          f"{pg['camera_frame_ms']['median']:.0f} ms")
  print(f"wrote {out}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
