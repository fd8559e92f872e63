"""Ctrl-C (KeyboardInterrupt) at any point of ``ftm-jax map`` (and of plot and grasp) leaves the
output directory exactly as it was, and says so in one line, status 130; an existing output is never
replaced without ``--force``.

``build_map`` is replaced by one returning tiny maps (no compile); the interruption is injected by
monkeypatching, in turn, the build, a map save, numpy's writer in the middle of a file, the summary
write, a picture and the commit's renames. After each, the directory listing (hidden files
included: no temporary or staging directory may remain) and every byte are compared with before.
"""

from __future__ import annotations

import contextlib
import functools
import io
import os

import numpy as np
import pytest

from ftm_jax import cli, files

NAMES = ("index", "middle")


def listing(d):
  if not d.exists():
    return None
  return {p.relative_to(d).as_posix(): (p.read_bytes() if p.is_file() else None)
          for p in sorted(d.rglob("*"))}


def run(argv):
  out, err = io.StringIO(), io.StringIO()
  with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
    rc = cli.main([str(a) for a in argv])
  return rc, out.getvalue(), err.getvalue()


@pytest.fixture
def fake_build(monkeypatch, tiny_maps):
  """build_map -> the tiny maps of the requested fingers; the pictures -> small PNG-named files
  (through the same atomic writer), so no compile and no matplotlib."""
  from ftm_jax.io import plots
  from ftm_jax.maps import build
  calls = []

  def build_map(hand, names, **kwargs):
    calls.append(list(names))
    return {n: tiny_maps[n] for n in names}

  def picture(*args, **kwargs):
    path = args[1]
    return files.write_bytes(plots.png_path(path), b"\x89PNG\r\n\x1a\nfake")

  monkeypatch.setattr(build, "build_map", build_map)
  monkeypatch.setattr(plots, "slice_figure", picture)
  monkeypatch.setattr(plots, "hand_figure", picture)
  return calls


def map_argv(out, *extra):
  return ["map", "--finger", ",".join(NAMES), "--voxel-size", "0.004", "--quiet", "--out", out,
          *extra]


def expected_outputs():
  return sorted([f"{n}.npz" for n in NAMES] + ["summary.json", "hand_ftm.png"]
                + [f"{n}_slices.png" for n in NAMES])


def test_a_whole_run_writes_every_output_and_nothing_else(fake_build, tmp_path):
  out = tmp_path / "new" / "out"
  rc, stdout, err = run(map_argv(out))
  assert rc == 0, err
  assert sorted(listing(out)) == expected_outputs()
  assert sorted(os.listdir(tmp_path / "new")) == ["out"]


def _interrupt_nth(monkeypatch, target, attr, n=1, before=None):
  """Make ``target.attr`` raise KeyboardInterrupt on its n-th call (calling ``before(*args)`` first,
  e.g. to write half a file); the other calls go through."""
  real, count = getattr(target, attr), [0]

  def wrapper(*args, **kwargs):
    count[0] += 1
    if count[0] == n:
      if before is not None:
        before(*args, **kwargs)
      raise KeyboardInterrupt
    return real(*args, **kwargs)

  monkeypatch.setattr(target, attr, wrapper)
  return count


def _half_an_npz(fh, **arrays):
  fh.write(b"PK\x03\x04 half a zip")


def _points():
  from ftm_jax.io import plots
  from ftm_jax.maps import build, ftm_map
  return {
      "build": lambda mp: _interrupt_nth(mp, build, "build_map"),
      "first save": lambda mp: _interrupt_nth(mp, ftm_map.FtmMap, "save", 1),
      "second save": lambda mp: _interrupt_nth(mp, ftm_map.FtmMap, "save", 2),
      "inside numpy's write": lambda mp: _interrupt_nth(mp, np, "savez_compressed", 2,
                                                        before=_half_an_npz),
      "summary": lambda mp: _interrupt_nth(mp, files, "write_text", 1),
      "3d picture": lambda mp: _interrupt_nth(mp, plots, "hand_figure"),
      "last slice picture": lambda mp: _interrupt_nth(mp, plots, "slice_figure", 2),
      "commit, after two renames": lambda mp: _interrupt_nth(mp, files.os, "replace", 3),
  }


@pytest.mark.parametrize("force", [False, True])
@pytest.mark.parametrize("point", list(_points()))
def test_interrupted_map_leaves_the_directory_as_it_was(fake_build, monkeypatch, tmp_path, point,
                                                        force):
  """Without --force into a fresh directory (which must not remain), with --force over a previous
  run's outputs (which must keep their bytes)."""
  out = tmp_path / "out"
  if force:
    assert run(map_argv(out))[0] == 0
    (out / "notes.txt").write_text("the user's own file")
  before = listing(out)
  calls = _points()[point](monkeypatch)
  if point == "commit, after two renames":  # count only the commit's renames, not the staging's
    real = files.Outputs.commit

    def commit(self):
      calls[0] = 0
      return real(self)
    monkeypatch.setattr(files.Outputs, "commit", commit)
  rc, _, err = run(map_argv(out, *(["--force"] if force else [])))
  assert rc == 130, err
  assert err == f"interrupted: nothing written to {out}\n"
  assert calls[0] >= 1, "the interruption was reached"
  assert listing(out) == before


def test_existing_outputs_are_checked_before_any_work(fake_build, tmp_path):
  """One existing output (here summary.json) is enough to refuse, before the build starts."""
  out = tmp_path / "out"
  out.mkdir()
  (out / "summary.json").write_text("{}")
  rc, _, err = run(map_argv(out))
  assert rc == 2 and "would overwrite" in err and "summary.json" in err and "--force" in err
  assert fake_build == [], "the build did not start"
  assert listing(out) == {"summary.json": b"{}"}


def test_interrupted_plot_and_grasp(fake_build, monkeypatch, tmp_path, tiny_maps):
  from ftm_jax.grasp import search
  from ftm_jax.io import plots
  maps = tmp_path / "maps"
  for n, m in tiny_maps.items():
    m.save(maps / f"{n}.npz")
  before = listing(tmp_path)
  _interrupt_nth(monkeypatch, plots, "hand_figure")
  rc, _, err = run(["plot", maps, "--out", tmp_path / "fig.png"])
  assert rc == 130 and err == f"interrupted: nothing written to {tmp_path}\n"
  assert listing(tmp_path) == before

  @functools.wraps(search.optimize_grasp)  # its signature: the command reads its defaults
  def interrupted(*args, **kwargs):
    raise KeyboardInterrupt

  monkeypatch.setattr(search, "optimize_grasp", interrupted)
  rc, _, err = run(["grasp", "--maps", maps, "--out", tmp_path / "g", "--quiet"])
  assert rc == 130 and err == f"interrupted: nothing written to {tmp_path / 'g'}\n"
  assert listing(tmp_path) == before
