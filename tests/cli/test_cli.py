"""The ``ftm-jax`` command line, run in-process through ``ftm_jax.cli.main``.

One full ``map`` run (index finger, the SMALL_MAP settings). ``load_hand`` is wrapped so that the CLI,
after really loading the bundled spec, works on the session's ``shadow`` Hand, whose compiled map
program (the same call as tests/maps' ``index_map``) is then built once for the whole test session.
``--quiet`` keeps the progress callback out of the program (a callback is part of its cache key).
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import jax
import numpy as np
import pytest

from ftm_jax import cli
from ftm_jax.maps import build_map, load_map

PNG = b"\x89PNG\r\n\x1a\n"
# tests/conftest.py's SMALL_MAP, as CLI arguments
VOXEL, CANDIDATES, CHUNK = 0.004, 1 << 15, 1 << 13
MAP_ARGS = ["map", "--hand", "shadow", "--finger", "index", "--voxel-size", str(VOXEL),
            "--candidates", str(CANDIDATES), "--chunk-size", str(CHUNK), "--quiet"]


@pytest.fixture(scope="module")
def session_hand(shadow):
  """Patch ``load_hand`` (module-wide) so a load of the bundled spec returns the session hand."""
  from ftm_jax.hand import model
  real = model.load_hand

  def load(name_or_path="shadow"):
    hand = real(name_or_path)
    return shadow if Path(hand.source).resolve() == Path(shadow.source).resolve() else hand

  mp = pytest.MonkeyPatch()
  mp.setattr(model, "load_hand", load)
  yield shadow
  mp.undo()


def run(argv):
  out, err = io.StringIO(), io.StringIO()
  with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
    rc = cli.main(argv)
  return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def mapped(session_hand, tmp_path_factory):
  out = tmp_path_factory.mktemp("cli") / "map"
  rc, stdout, stderr = run(MAP_ARGS + ["--out", str(out)])
  return out, rc, stdout, stderr


def assert_usage_error(rc, stderr, *words):
  assert rc == cli.EXIT_USAGE, f"exit status {rc}, expected 2; stderr: {stderr!r}"
  lines = stderr.strip().splitlines()
  assert len(lines) == 1 and lines[0].startswith("error: "), f"want one 'error:' line: {stderr!r}"
  assert "Traceback" not in stderr
  for w in words:
    assert w in lines[0], f"the error should mention {w!r}: {lines[0]}"


def test_map_writes_maps_summary_and_pictures(mapped, shadow):
  out, rc, stdout, stderr = mapped
  assert rc == 0, f"exit status {rc}: {stderr}"
  assert stderr == "", "--quiet: nothing on stderr"
  # these settings cover the workspace thinly (a median of a few candidates per voxel): said once,
  # below the summary table, naming the finger
  warned = [line for line in stdout.splitlines() if line.startswith("warning: index: ")]
  assert warned and any("candidates per reachable voxel" in line for line in warned)
  for name in ("index.npz", "summary.json", "hand_ftm.png", "index_slices.png"):
    assert (out / name).is_file() and (out / name).stat().st_size > 0, f"{name} not written"
  for name in ("hand_ftm.png", "index_slices.png"):
    assert (out / name).read_bytes()[:8] == PNG
  assert sorted(p.name for p in out.iterdir()) == ["hand_ftm.png", "index.npz", "index_slices.png",
                                                   "summary.json"], "only the index finger"
  m = load_map(out / "index.npz")
  assert m.finger == "index" and m.voxel_size == VOXEL and m.metadata["candidates"] == CANDIDATES
  # the summary table: header and the index row with its numbers
  lines = stdout.splitlines()
  head = next(i for i, l in enumerate(lines) if l.startswith("finger"))
  assert "FI (N)" in lines[head] and "FtM (N)" in lines[head]
  row = lines[head + 2].split()
  assert row[0] == "index" and int(row[1]) == m.num_reachable and int(row[2]) == CANDIDATES
  s = m.summary()
  assert f"{s['fi'][0]:.2f} - {s['fi'][1]:.2f}" in lines[head + 2]
  assert f"{s['ftm'][0]:.2f} - {s['ftm'][1]:.2f}" in lines[head + 2]
  assert not any(l.startswith(("thumb", "middle")) for l in lines)
  summary = json.loads((out / "summary.json").read_text())
  assert summary["voxel_size_m"] == VOXEL and summary["candidates"] == CANDIDATES
  assert [r["finger"] for r in summary["fingers"]] == ["index"]
  assert summary["fingers"][0]["voxels"] == m.num_reachable
  assert summary["pruned"] == ["index"]  # --prune auto on the CPU


def test_map_equals_the_library_map(mapped, shadow):
  """The CLI's map is build_map's with the same arguments and key (seed 0), array for array."""
  out, rc, _, _ = mapped
  assert rc == 0
  m = load_map(out / "index.npz")
  lib = build_map(shadow, "index", key=jax.random.key(0), voxel_size=VOXEL,
                  candidates=CANDIDATES, chunk_size=CHUNK)
  for name in ("reachable", "q", "fi", "dmi", "jli", "ftm", "radius", "counts"):
    assert np.array_equal(getattr(m, name), getattr(lib, name)), f"CLI and library differ: {name}"


def test_map_refuses_to_overwrite(mapped):
  out, rc, _, _ = mapped
  assert rc == 0
  files = sorted(out.iterdir())
  before = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in files}
  rc, stdout, stderr = run(MAP_ARGS + ["--out", str(out)])
  assert_usage_error(rc, stderr, "--force", str(out))
  after = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(out.iterdir())}
  assert after == before, "a refused run must leave the existing outputs untouched"


def test_map_out_is_a_file(tmp_path):
  f = tmp_path / "file"
  f.write_text("keep")
  rc, _, stderr = run(MAP_ARGS + ["--out", str(f)])
  assert_usage_error(rc, stderr, "not a directory", "--out")
  assert f.read_text() == "keep"


def test_map_missing_hand_file(tmp_path):
  p = tmp_path / "nope.toml"
  rc, _, stderr = run(["map", "--hand", str(p), "--out", str(tmp_path / "o")])
  assert_usage_error(rc, stderr, str(p), "not found")
  assert not (tmp_path / "o").exists(), "nothing is written on an error"


def test_map_malformed_toml(tmp_path):
  p = tmp_path / "bad.toml"
  p.write_text('name = "x"\n[fingers.index\n')
  rc, _, stderr = run(["map", "--hand", str(p), "--out", str(tmp_path / "o")])
  assert_usage_error(rc, stderr, str(p), "TOML")
  assert not (tmp_path / "o").exists()


def test_map_unknown_finger(session_hand, tmp_path):
  rc, _, stderr = run(MAP_ARGS[:4] + ["index,pinky", "--out", str(tmp_path / "o")])
  assert_usage_error(rc, stderr, "pinky", "thumb")
  assert not (tmp_path / "o").exists()


def test_map_bad_prune_value(session_hand, tmp_path):
  rc, _, stderr = run(MAP_ARGS + ["--prune", "maybe", "--out", str(tmp_path / "o")])
  assert_usage_error(rc, stderr, "--prune", "'auto', 'on', 'off'")
  assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("flag,value", [("--voxel-size", "0"), ("--voxel-size", "-0.002"),
                                        ("--candidates", "0"), ("--candidates", "-5"),
                                        ("--chunk-size", "0")])
def test_map_non_positive_numbers(session_hand, tmp_path, flag, value):
  argv = list(MAP_ARGS)
  argv[argv.index(flag) + 1] = value
  rc, _, stderr = run(argv + ["--out", str(tmp_path / "o")])
  assert_usage_error(rc, stderr, flag, "positive")
  assert not (tmp_path / "o").exists()


def test_plot_a_saved_map(mapped, tmp_path):
  out, rc, _, _ = mapped
  assert rc == 0
  fig = tmp_path / "fig.png"
  rc, stdout, stderr = run(["plot", str(out / "index.npz"), "--out", str(fig), "--axis", "2",
                            "--index", "10"])
  assert rc == 0, stderr
  for p in (fig, tmp_path / "fig_3d.png"):
    assert p.read_bytes()[:8] == PNG and p.stat().st_size > 20_000, f"{p} not a picture"
    assert str(p) in stdout
  before = fig.read_bytes()
  rc, _, stderr = run(["plot", str(out / "index.npz"), "--out", str(fig)])
  assert_usage_error(rc, stderr, "--force")
  assert fig.read_bytes() == before


def test_plot_a_directory(small_maps, tmp_path):
  """A directory of several maps: one 3D view of all and a slice figure per finger."""
  d = tmp_path / "maps"
  for n in ("index", "thumb"):
    small_maps[n].save(d / f"{n}.npz")
  fig = tmp_path / "all.png"
  rc, stdout, stderr = run(["plot", str(d), "--out", str(fig)])
  assert rc == 0, stderr
  for p in (fig, tmp_path / "all_index.png", tmp_path / "all_thumb.png"):
    assert p.read_bytes()[:8] == PNG, f"{p} not written"
  assert sorted(p.name for p in tmp_path.glob("*.png")) == ["all.png", "all_index.png",
                                                           "all_thumb.png"]


def test_plot_errors(tmp_path):
  rc, _, stderr = run(["plot", str(tmp_path / "none.npz"), "--out", str(tmp_path / "f.png")])
  assert_usage_error(rc, stderr, "none.npz", "not found")
  bad = tmp_path / "bad.npz"
  bad.write_text("not a map")
  rc, _, stderr = run(["plot", str(bad), "--out", str(tmp_path / "f.png")])
  assert_usage_error(rc, stderr, "bad.npz")
  (tmp_path / "empty").mkdir()
  rc, _, stderr = run(["plot", str(tmp_path / "empty"), "--out", str(tmp_path / "f.png")])
  assert_usage_error(rc, stderr, "no .npz")
  assert not (tmp_path / "f.png").exists()


def test_cli_map_refine_reaches_build_map(monkeypatch, tmp_path):
  """``ftm-jax map --refine K`` passes ``refine=K`` to ``build_map`` (stubbed: nothing compiles)."""
  from ftm_jax import cli
  from ftm_jax.maps import build as build_mod

  seen = {}

  class Stop(Exception):
    pass

  def stub(hand, names, **kw):
    seen.update(kw)
    raise Stop

  monkeypatch.setattr(build_mod, "build_map", stub)
  for argv, want in ((["--refine", "16"], 16), ([], 0)):
    seen.clear()
    with pytest.raises(Stop):
      cli.main(["map", "--finger", "index", "--quiet", "--no-plot", "--out",
                str(tmp_path / str(want))] + argv)
    assert seen["refine"] == want
