"""Headless Chromium for the page tests: Debian's ``chromium`` and ``chromium-driver`` through
selenium, with software WebGL (SwiftShader), the browser console captured, and helpers that wait
for a viewer to be drawn and read its pixels.

``.ci/run`` installs the two Debian packages when it runs as root; selenium comes with the ``test``
extra. Without them the page tests are skipped, saying what to install. ``FTM_CHROMIUM`` and
``FTM_CHROMEDRIVER`` override the executables' paths.
"""

from __future__ import annotations

import io
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = os.environ.get("FTM_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = (os.environ.get("FTM_CHROMEDRIVER") or shutil.which("chromedriver")
                or "/usr/bin/chromedriver")
INSTALL = ("apt-get install -y chromium chromium-driver (Debian; `python3 tasks.py test` does "
           "this as root) and pip install selenium (in the test extra: pip install -e '.[test]')")
FLAGS = ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--use-angle=swiftshader",
         "--enable-unsafe-swiftshader", "--window-size=1024,720", "--hide-scrollbars",
         "--force-device-scale-factor=1")
#: Longest wait for a page or a redraw (software WebGL on a busy 2-core machine is slow).
TIMEOUT_S = 90.0


def start_browser():
  """A headless Chromium driven by selenium, or ``pytest.skip`` saying what to install."""
  try:
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service
  except ImportError:
    pytest.skip(f"browser tests need selenium and Chromium: {INSTALL}")
  for exe in (CHROMIUM, CHROMEDRIVER):
    if not Path(exe).is_file():
      pytest.skip(f"browser tests need {exe}: {INSTALL}")
  opts = Options()
  opts.binary_location = CHROMIUM
  for flag in FLAGS:
    opts.add_argument(flag)
  opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
  driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
  driver.set_window_size(1024, 720)
  driver.set_script_timeout(TIMEOUT_S)
  return driver


def severe(driver) -> list[str]:
  """The browser console's SEVERE entries since the last call (errors, uncaught exceptions)."""
  return [e["message"] for e in driver.get_log("browser") if e["level"] == "SEVERE"]


def wait_for(driver, script: str, timeout: float = TIMEOUT_S):
  """Poll a JavaScript expression (``return ...``) until it is truthy; its value."""
  t0 = time.perf_counter()
  while time.perf_counter() - t0 < timeout:
    value = driver.execute_script(script)
    if value:
      return value
    time.sleep(0.05)
  raise AssertionError(f"timed out after {timeout:.0f} s waiting for: {script}")


def open_page(driver, path, viewer_id: str = "ftm-view") -> float:
  """Load a page and wait for its viewer's first drawn frame; that time (ms since navigation)."""
  driver.get(Path(path).resolve().as_uri())
  return wait_for(driver, f"var v = window.ftmViewers && window.ftmViewers[{viewer_id!r}]; "
                          "return v && v.firstRenderMs;")


def settled(driver, viewer_id: str, updates_before: int) -> None:
  """Wait until the viewer finished a control's update and two more frames were drawn."""
  wait_for(driver, f"return window.ftmViewers[{viewer_id!r}].updates > {updates_before};")
  driver.execute_async_script("var done = arguments[arguments.length - 1]; "
                              "requestAnimationFrame(function () { requestAnimationFrame("
                              "function () { done(true); }); });")


def updates(driver, viewer_id: str = "ftm-view") -> int:
  return int(driver.execute_script(f"return window.ftmViewers[{viewer_id!r}].updates;"))


def pixels(element) -> np.ndarray:
  """The element's screenshot (scrolled to the top of the window first, so that it is whole) as an
  (h, w, 3) float array in [0, 1]."""
  from matplotlib.image import imread
  element.parent.execute_script("arguments[0].scrollIntoView({block: 'start'});", element)
  return imread(io.BytesIO(element.screenshot_as_png), format="png")[..., :3]


def changed_fraction(a: np.ndarray, b: np.ndarray) -> float:
  """The fraction of pixels that differ between two screenshots of one element."""
  assert a.shape == b.shape, f"screenshots of different sizes {a.shape} and {b.shape}"
  return float(np.mean(np.any(np.abs(a - b) > 2 / 255, axis=-1)))


def assert_drawn(img: np.ndarray, what: str) -> None:
  """A screenshot that is not blank: varied pixels, many colours, a good part not background."""
  background = np.all(img > 0.96, axis=-1)
  colours = len(np.unique((img * 255).astype(np.uint8).reshape(-1, 3), axis=0))
  assert img.std() > 0.05 and colours > 200 and background.mean() < 0.97, \
      (f"{what} looks blank: pixel std {img.std():.3f}, {colours} colours, "
       f"{background.mean():.1%} background")
