#!/usr/bin/env python3
"""Quick start without anything but Python 3.11+ and pip.

    python3 tasks.py map    # whole-hand FtM map of the bundled Shadow Hand: summary + picture in out/
    python3 tasks.py test   # the test suite

Each command first creates ``.venv`` beside this file and installs ftm_jax with its test extras into
it (once; again when pyproject.toml changes), then runs inside it. ``test`` also makes sure the
viewer's browser tests have Debian's ``chromium`` and ``chromium-driver``: as root on a Debian-like
system it installs them with apt-get when they are missing (``FTM_JAX_NO_BROWSER=1`` skips that);
otherwise those tests are skipped and say what to install. Extra arguments are passed on
(``python3 tasks.py map --voxel-size 0.003``, ``python3 tasks.py test -k geometry``).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
PY = BIN / "python"
STAMP = VENV / ".ftm_jax-installed"


def _ensure_env() -> None:
  want = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()
  if STAMP.exists() and STAMP.read_text() == want and PY.exists():
    return
  if not PY.exists():
    print(f"[tasks] creating {VENV}", flush=True)
    venv.EnvBuilder(with_pip=True).create(VENV)
  print("[tasks] installing ftm_jax[test] into .venv (first run: a few minutes)", flush=True)
  subprocess.check_call([str(PY), "-m", "pip", "install", "-q", "--upgrade", "pip"])
  subprocess.check_call([str(PY), "-m", "pip", "install", "-q", "-e", f"{ROOT}[test]"])
  STAMP.write_text(want)


def _ensure_browser() -> None:
  """Debian's chromium + chromium-driver for the page tests, installed as root when missing."""
  if shutil.which("chromium") and shutil.which("chromedriver"):
    return
  if os.environ.get("FTM_JAX_NO_BROWSER") or not shutil.which("apt-get") or \
      not hasattr(os, "geteuid") or os.geteuid() != 0:
    print("[tasks] chromium/chromedriver not found: the browser tests will be skipped "
          "(apt-get install chromium chromium-driver)", flush=True)
    return
  print("[tasks] installing Debian's chromium and chromium-driver for the browser tests", flush=True)
  env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
  ok = subprocess.call(["apt-get", "update", "-qq"], env=env) == 0 and subprocess.call(
      ["apt-get", "install", "-y", "-qq", "--no-install-recommends", "chromium",
       "chromium-driver"], env=env, stdout=subprocess.DEVNULL) == 0
  if not ok:
    print("[tasks] apt-get failed: the browser tests will be skipped", flush=True)


def main(argv: list[str]) -> int:
  if not argv or argv[0] not in ("map", "test"):
    print(__doc__)
    return 2
  _ensure_env()
  cmd, rest = argv[0], argv[1:]
  if cmd == "map":
    out = [] if any(a.startswith("--out") for a in rest) else ["--out", str(ROOT / "out" / "shadow")]
    return subprocess.call([str(BIN / "ftm-jax"), "map", *out, *rest])
  _ensure_browser()
  return subprocess.call([str(PY), "-m", "pytest", *rest], cwd=ROOT)


if __name__ == "__main__":
  sys.exit(main(sys.argv[1:]))
