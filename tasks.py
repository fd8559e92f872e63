#!/usr/bin/env python3
"""Quick start without anything but Python 3.11+ and pip.

    python3 tasks.py map    # whole-hand FtM map of the bundled Shadow Hand: summary + picture in out/
    python3 tasks.py test   # the test suite

Each command first creates ``.venv`` beside this file and installs ftm_jax with its test extras into
it (once; again when pyproject.toml changes), then runs inside it. Extra arguments are passed on
(``python3 tasks.py map --voxel-size 0.003``, ``python3 tasks.py test -k geometry``).
"""

from __future__ import annotations

import hashlib
import os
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


def main(argv: list[str]) -> int:
  if not argv or argv[0] not in ("map", "test"):
    print(__doc__)
    return 2
  _ensure_env()
  cmd, rest = argv[0], argv[1:]
  if cmd == "map":
    out = [] if any(a.startswith("--out") for a in rest) else ["--out", str(ROOT / "out" / "shadow")]
    return subprocess.call([str(BIN / "ftm-jax"), "map", *out, *rest])
  return subprocess.call([str(PY), "-m", "pytest", *rest], cwd=ROOT)


if __name__ == "__main__":
  sys.exit(main(sys.argv[1:]))
