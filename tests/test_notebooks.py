"""Execute every notebook in notebooks/ with nbclient (the venv's python3 kernel) and fail on any
error. Each runs in its own temporary working directory, so the files it writes stay out of the tree;
they run concurrently (one kernel process each).
"""

from __future__ import annotations

import concurrent.futures
import os
import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks():
  assert NOTEBOOKS, "notebooks/ holds no .ipynb"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_committed_notebook_has_no_outputs(path):
  nb = nbformat.read(path, as_version=4)
  nbformat.validate(nb)
  for i, cell in enumerate(nb.cells):
    if cell.cell_type == "code":
      assert not cell.outputs and cell.execution_count is None, \
          f"{path.name} cell {i}: clear the outputs before committing"


def _execute(path: Path, workdir: Path):
  """Run one notebook in ``workdir``; returns the executed notebook or the exception it raised."""
  nb = nbformat.read(path, as_version=4)
  client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                   resources={"metadata": {"path": str(workdir)}})
  try:
    client.execute()  # raises CellExecutionError, naming the cell, on any error
  except Exception as e:  # noqa: BLE001  (reported by the notebook's own test below)
    return e
  return nb


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
  """Every notebook executed, all at once (each kernel is its own process, so they overlap on the
  CPU: the suite waits for the slowest, not for the sum). name -> (notebook or exception, workdir)."""
  # the kernelspec's argv is "python": jupyter_client maps it to sys.executable (the venv's);
  # PATH is set too, for anything the kernel starts
  mp = pytest.MonkeyPatch()
  mp.setenv("PATH", str(Path(sys.executable).parent) + os.pathsep + os.environ["PATH"])
  dirs = {p.stem: tmp_path_factory.mktemp(p.stem) for p in NOTEBOOKS}
  with concurrent.futures.ThreadPoolExecutor(max_workers=len(NOTEBOOKS)) as pool:
    futures = {p.stem: pool.submit(_execute, p, dirs[p.stem]) for p in NOTEBOOKS}
    out = {name: (f.result(), dirs[name]) for name, f in futures.items()}
  mp.undo()
  return out


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path, executed):
  nb, workdir = executed[path.stem]
  if isinstance(nb, Exception):
    raise nb
  for i, cell in enumerate(nb.cells):
    if cell.cell_type == "code":
      errors = [o for o in cell.outputs if o.output_type == "error"]
      assert not errors, f"{path.name} cell {i} raised {errors[0].ename}"
  if path.stem == "index_map":
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert "38.17" in text and "62.67" in text, "the paper's ranges are printed beside the map's"
    images = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if "image/png" in o.get("data", {})]
    assert len(images) == 2, f"expected the slice figure and the 3D view, got {len(images)} images"
    assert (workdir / "index_slices.png").is_file() and (workdir / "index_3d.png").is_file()
