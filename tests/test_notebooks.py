"""Execute every notebook in notebooks/ with nbclient (the venv's python3 kernel) and fail on any
error. Each runs in its own temporary working directory, so the files it writes stay out of the tree;
they run concurrently (one kernel process each), from the moment the suite is collected
(tests/notebook_runner.py).
"""

from __future__ import annotations

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

import notebook_runner  # noqa: E402

NOTEBOOKS = notebook_runner.NOTEBOOKS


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


@pytest.fixture(scope="module")
def executed(request):
  """Every notebook executed (started in the background when the suite was collected: see
  tests/notebook_runner.py; started here if it was not). name -> (notebook or exception,
  workdir)."""
  run = request.config.stash.get(notebook_runner.RUN, None)
  if run is None:
    run = notebook_runner.Run()
    request.addfinalizer(run.close)
  return run.results()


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
