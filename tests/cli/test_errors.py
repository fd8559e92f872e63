"""The command line's errors as a person meets them: one line naming the file or option and what was
expected, status 2, no traceback; the pose command's warning for a map built from an edited spec;
``plot --out`` names without ``.png``.

Most cases run in-process on ``make_tiny_map`` files (no build); a handful run ``python -m
ftm_jax.cli`` as a real subprocess, to see what reaches a terminal.
"""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ftm_jax import cli

REPO = Path(__file__).resolve().parents[2]
PNG = b"\x89PNG\r\n\x1a\n"


def run(argv):
  out, err = io.StringIO(), io.StringIO()
  with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
    rc = cli.main([str(a) for a in argv])
  return rc, out.getvalue(), err.getvalue()


def one_error_line(rc, err, *words):
  assert rc == 2, (rc, err)
  lines = err.splitlines()
  assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
  for w in words:
    assert str(w) in lines[0], (w, lines[0])
  return lines[0]


@pytest.fixture(scope="module")
def saved(tmp_path_factory, tiny_maps):
  d = tmp_path_factory.mktemp("errors")
  for n, m in tiny_maps.items():
    m.save(d / "maps" / f"{n}.npz")
  return {"dir": d / "maps", "index": d / "maps" / "index.npz"}


# --- real subprocesses: what a terminal shows ---------------------------------------------------

def _cli(*argv, cwd=REPO):
  env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
  return subprocess.run([sys.executable, "-m", "ftm_jax.cli", *map(str, argv)], cwd=cwd, env=env,
                        capture_output=True, text=True, timeout=120)


def test_subprocess_help_and_usage_errors():
  """``pose --help`` used to raise ValueError (a tuple metavar on a positional), ``pose`` alone and
  ``pose MAP X Y`` TypeError (in-process: test_matrix.py); ``python -m ftm_jax.cli`` did not run
  at all (no __main__)."""
  p = _cli("pose", "--help")
  assert p.returncode == 0 and p.stdout.startswith("usage: ftm-jax pose") and p.stderr == "", p
  assert "MAP X Y Z" in p.stdout
  p = _cli("pose")
  one_error_line(p.returncode, p.stderr, "required", "MAP, X, Y, Z")


def test_subprocess_bad_values(saved, tmp_path):
  """``plot --index 999`` used to end in IndexError; a directory given as a map said "not found"."""
  p = _cli("plot", saved["index"], "--out", tmp_path / "f.png", "--axis", "2", "--index", "999")
  line = one_error_line(p.returncode, p.stderr, "--index", "999", "0 to 1")
  assert str(saved["index"]) in line
  p = _cli("pose", saved["dir"], "0", "0", "0")
  one_error_line(p.returncode, p.stderr, str(saved["dir"]), "is a directory", "map file")
  assert list(tmp_path.iterdir()) == []


# --- in-process: the listed defects -------------------------------------------------------------

def test_plot_index_off_the_grid(saved, tmp_path):
  """A layer beyond the map's grid (or below 0) is refused before drawing, naming the layers."""
  rc, _, err = run(["plot", saved["index"], "--out", tmp_path / "f.png", "--axis", "0",
                    "--index", "4"])
  one_error_line(rc, err, "--index", "4 layers, 0 to 3", "'index'")
  rc, _, err = run(["plot", saved["index"], "--out", tmp_path / "f.png", "--index", "-1"])
  one_error_line(rc, err, "--index", ">= 0")
  rc, _, err = run(["plot", saved["dir"], "--out", tmp_path / "f.png", "--axis", "2",
                    "--index", "2"])  # every tiny map has 2 layers along Z
  one_error_line(rc, err, "--index", "0 to 1")
  assert list(tmp_path.iterdir()) == []


def test_plot_out_without_png_reports_and_checks_the_files_written(saved, tmp_path):
  """``--out STEM`` writes STEM.png and STEM_3d.png, reports exactly those, and refuses (before
  drawing) when STEM.png exists, although STEM does not. It used to report 'STEM' and overwrite
  STEM.png silently."""
  stem = tmp_path / "fig"
  rc, out, err = run(["plot", saved["index"], "--out", stem])
  assert rc == 0, err
  written = [tmp_path / "fig.png", tmp_path / "fig_3d.png"]
  assert out.strip() == "wrote " + ", ".join(str(p) for p in written)
  assert sorted(tmp_path.iterdir()) == written
  for p in written:
    assert p.read_bytes()[:8] == PNG
  before = written[0].read_bytes()
  rc, _, err = run(["plot", saved["index"], "--out", stem])
  one_error_line(rc, err, "would overwrite", "fig.png", "--force")
  assert written[0].read_bytes() == before
  rc, out, err = run(["plot", saved["index"], "--out", stem, "--force"])
  assert rc == 0 and str(written[0]) in out


def test_pose_on_a_directory_and_a_text_file(saved, tmp_path):
  rc, _, err = run(["pose", saved["dir"], "0", "0", "0"])
  one_error_line(rc, err, "is a directory", "expected a map file")
  text = tmp_path / "notes.npz"
  text.write_text("not a map\n")
  rc, _, err = run(["pose", text, "0", "0", "0"])
  line = one_error_line(rc, err, str(text), "not an ftm_jax map (.npz) file")
  assert "allow_pickle" not in line


@pytest.mark.parametrize("argv, words", [
    (["map", "--hand", "leap"], ["leap", "not a bundled hand", "['shadow']", "not a file"]),
    (["map", "--hand", "{tmp}"], ["is a directory", "hand spec file"]),
    (["grasp", "--maps", "{index}"], ["--maps", "is a file", "directory of maps"]),
    (["grasp", "--maps", "{dir}", "--voxel-size", "0.003"], ["--voxel-size", "only when building"]),
    (["grasp", "--fingers", "thumb,thumb", "--maps", "{dir}"], ["--fingers", "more than once"]),
    (["map", "--finger", "pinky"], ["--finger", "pinky", "thumb"]),
    (["map", "--seed", "1.5"], ["--seed", "whole number", "'1.5'"]),
    (["pose", "{index}", "0", "nan", "0"], ["argument Y", "finite", "'nan'"]),
])
def test_one_line_errors(saved, tmp_path, argv, words):
  argv = [a.format(tmp=tmp_path, **saved) for a in argv]
  rc, _, err = run(argv + ([] if argv[0] == "pose" else ["--out", tmp_path / "o"]))
  one_error_line(rc, err, *words)


class Started(Exception):
  pass


def test_pose_warns_when_the_spec_was_edited(saved, tmp_path, monkeypatch, tiny_maps):
  """The map records the spec text it was built from. Given a hand whose spec now differs, pose
  says so in one warning line naming both files, then goes on (here: to the stubbed lookup)."""
  from ftm_jax.hand.model import bundled_spec_path
  from ftm_jax.maps import pose as pose_mod
  spec = bundled_spec_path("shadow")
  edited = tmp_path / "edited.toml"
  text = spec.read_text(encoding="utf-8").replace('mjcf = "shadow_hand.xml"',
                                                  f'mjcf = "{spec.parent / "shadow_hand.xml"}"')
  edited.write_text(text.replace("f_max = 100.0", "f_max = 80.0"), encoding="utf-8")

  def stub(*args, **kwargs):
    raise Started

  monkeypatch.setattr(pose_mod, "best_pose", stub)
  err = io.StringIO()
  for hand_args, warned in ((["--hand", str(edited)], True), ([], False)):
    err.seek(0)
    err.truncate()
    with contextlib.redirect_stderr(err), pytest.raises(Started):
      cli.main(["pose", str(saved["index"]), "0.07", "0", "-0.05", *hand_args])
    lines = err.getvalue().splitlines()
    if warned:
      assert len(lines) == 1 and lines[0].startswith("warning: "), lines
      assert str(saved["index"]) in lines[0] and str(edited.resolve()) in lines[0]
      assert "the results use the current spec" in lines[0]
    else:
      assert lines == [], "the spec the map was built from: no warning"
  # the map's own hand_source edited on disk: the same warning
  m = tiny_maps["index"]
  import dataclasses
  moved = dataclasses.replace(m, metadata={**m.metadata, "hand_source": str(edited)})
  path = moved.save(tmp_path / "moved.npz")
  err.seek(0)
  err.truncate()
  with contextlib.redirect_stderr(err), pytest.raises(Started):
    cli.main(["pose", str(path), "0.07", "0", "-0.05"])
  assert err.getvalue().count("warning: ") == 1 and str(edited.resolve()) in err.getvalue()
