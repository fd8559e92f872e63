"""Executes notebooks/ in the background (tests/test_notebooks.py's ``executed`` waits for them).

The notebooks' kernels are processes of their own that spend most of their time compiling (one core
each); started as soon as the suite is collected (tests/conftest.py, only when the notebook tests
are selected), they run beside the first tests instead of after them. A module of its own, not
conftest: tests/conftest.py is imported as "conftest" too, so ``from conftest import ...`` is
ambiguous.
"""

from __future__ import annotations

import concurrent.futures
import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

#: Where tests/conftest.py keeps the background run (pytest's config stash, not a global).
RUN = pytest.StashKey()
NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def _execute(path: Path, workdir: Path, env: dict):
  """Run one notebook in ``workdir``; returns the executed notebook or the exception it raised."""
  import nbclient
  import nbformat
  nb = nbformat.read(path, as_version=4)
  client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                   resources={"metadata": {"path": str(workdir)}})
  # the kernel's own stderr (its start-up warnings) goes to a file beside the notebook's outputs,
  # not to the terminal the suite reports on
  with open(workdir / "kernel-stderr.log", "w") as log:
    try:
      client.execute(env=env, stderr=log)  # raises CellExecutionError, naming the cell, on error
    except Exception as e:  # noqa: BLE001  (reported by the notebook's own test)
      return e
  return nb


class Run:
  """Every notebook executing at once, each in its own temporary working directory."""

  def __init__(self):
    self.root = Path(tempfile.mkdtemp(prefix="ftm_jax_notebooks_"))
    # the kernelspec's argv is "python": jupyter_client maps it to sys.executable (the venv's);
    # PATH leads with the venv too, for anything the kernel starts
    env = dict(os.environ, PATH=str(Path(sys.executable).parent) + os.pathsep
               + os.environ.get("PATH", ""))
    self.dirs = {p.stem: self.root / p.stem for p in NOTEBOOKS}
    for d in self.dirs.values():
      d.mkdir()
    self.pool = concurrent.futures.ThreadPoolExecutor(max_workers=max(1, len(NOTEBOOKS)))
    self.futures = {p.stem: self.pool.submit(_execute, p, self.dirs[p.stem], env)
                    for p in NOTEBOOKS}

  def results(self) -> dict:
    """name -> (executed notebook or exception, working directory), once all have finished."""
    return {name: (f.result(), self.dirs[name]) for name, f in self.futures.items()}

  def close(self) -> None:
    self.pool.shutdown(wait=True)
    shutil.rmtree(self.root, ignore_errors=True)
