"""The bundled hand ships in a normal (non-editable) install.

Builds the distribution from a copy of the source tree (so no build/ or egg-info lands in the repo):
`pip wheel --no-deps --no-build-isolation` with this interpreter when it can build wheels (setuptools
>= 70.1, or the `wheel` package), else setuptools' `build_py` (the same files a wheel's purelib holds:
packages plus package_data; a venv made by tasks.py has Python 3.11's setuptools 65.5 and no `wheel`,
where `pip wheel --no-build-isolation` fails with "invalid command 'bdist_wheel'"). Checks the file
list, then loads the bundled hand in a fresh interpreter that imports ftm_jax from the built tree
only (the editable install's finder comes after sys.path).
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

from hand_testlib import REPO

WANT = ("ftm_jax/assets/mjcf/shadow_hand.xml", "ftm_jax/assets/mjcf/shadow_hand.toml",
        "ftm_jax/io/viewer.js", "ftm_jax/io/viewer.css", "ftm_jax/cli/view.py",
        "ftm_jax/cli/compare.py")
SOURCES = ("pyproject.toml", "README.md", "LICENSE", "ftm_jax", "assets")  # what the build reads


def _can_build_wheels() -> bool:
  version = tuple(int(x) for x in importlib.metadata.version("setuptools").split(".")[:2])
  return version >= (70, 1) or importlib.util.find_spec("wheel") is not None


def _build(tmp_path: Path) -> tuple[list[str], Path]:
  """Build from a copy of the tree; return (file list relative to site-packages, that root)."""
  src = tmp_path / "src"
  src.mkdir()
  for name in SOURCES:
    p = REPO / name
    if p.is_dir():
      shutil.copytree(p, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    elif p.is_file():
      shutil.copy2(p, src / name)
  env = {**os.environ, "PIP_NO_INPUT": "1", "PIP_DISABLE_PIP_VERSION_CHECK": "1"}
  root = tmp_path / "site"
  if _can_build_wheels():
    out = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(out), "."], cwd=src, env=env, check=True, timeout=300)
    (whl,) = out.glob("ftm_jax-*.whl")
    with zipfile.ZipFile(whl) as z:
      names = z.namelist()
      z.extractall(root)
  else:
    subprocess.run([sys.executable, "-c", "import setuptools; setuptools.setup()", "-q",
                    "build_py", "--build-lib", str(root)], cwd=src, env=env, check=True,
                   timeout=300, capture_output=True)
    names = [p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file()]
  return names, root


def test_bundled_hand_is_in_the_distribution_and_loads_from_it(tmp_path):
  names, root = _build(tmp_path)
  for w in WANT:
    assert w in names, (w, sorted(n for n in names if "assets" in n))
  assert "ftm_jax/hand/model.py" in names
  # the `ftm-jax` entry point (ftm_jax.cli:main) and `python -m ftm_jax.cli` ship too (the
  # package list once left ftm_jax.cli out, so a normal install had a script that could not import)
  assert "ftm_jax/cli/__init__.py" in names and "ftm_jax/cli/__main__.py" in names
  assert "ftm_jax/files.py" in names
  # the spec's `mjcf` (relative to the spec) resolves inside the built package
  code = ("import ftm_jax, ftm_jax.hand.model as hm; h = hm.load_hand('shadow'); "
          "print(ftm_jax.__file__); print(hm.bundled_spec_path('shadow')); print(h.mjcf); "
          "print(','.join(h.fingers))")
  env = {**os.environ, "PYTHONPATH": str(root), "JAX_PLATFORMS": "cpu"}
  run = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True,
                       text=True, timeout=300)
  assert run.returncode == 0, run.stderr
  init, spec, mjcf, fingers = run.stdout.strip().splitlines()[-4:]
  for p in (init, spec, mjcf):
    assert Path(p).resolve().is_relative_to(root.resolve()), (p, root)
  assert Path(spec).name == "shadow_hand.toml" and Path(mjcf).name == "shadow_hand.xml"
  assert fingers == "thumb,index,middle,ring,little"
