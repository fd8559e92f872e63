"""``ftm-jax view`` and ``ftm-jax compare`` run as a person would: --help, no arguments, the pages
written (from toy maps, and once from the session's real whole-hand maps), and every bad input
answered by one ``error:`` line and exit status 2, nothing overwritten without --force."""

from __future__ import annotations

import contextlib
import io
import sys
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("plotly")

from ftm_jax import cli  # noqa: E402


def run(argv):
  out, err = io.StringIO(), io.StringIO()
  with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
    try:
      rc = cli.main(argv)
    except SystemExit as e:  # argparse: --help (0) and usage errors (2)
      rc = e.code
  return rc, out.getvalue(), err.getvalue()


def assert_usage_error(rc, stderr, *words):
  assert rc == cli.EXIT_USAGE, f"exit status {rc}, expected 2; stderr: {stderr!r}"
  lines = [l for l in stderr.strip().splitlines() if l.startswith("error: ")]
  assert len(lines) == 1 and stderr.strip().splitlines() == lines, \
      f"want exactly one 'error:' line: {stderr!r}"
  assert "Traceback" not in stderr
  for w in words:
    assert w in lines[0], f"the error should mention {w!r}: {lines[0]}"


@pytest.fixture
def saved(toy_maps, tmp_path):
  """Toy maps A (as made) and B (FtM 1.2 times A's on the index finger) in two directories."""
  a = toy_maps()
  b = dict(a, index=replace(a["index"], ftm=(a["index"].ftm * 1.2).astype(np.float32)))
  for name, maps in (("a", a), ("b", b)):
    for m in maps.values():
      m.save(tmp_path / name / f"{m.finger}.npz")
  return tmp_path / "a", tmp_path / "b"


@pytest.mark.parametrize("command", ["view", "compare"])
def test_help_and_no_arguments(command):
  rc, out, err = run([command, "--help"])
  assert rc == 0 and "-o OUT" in out and "--lod" in out and err == ""
  rc, out, err = run([command])
  assert rc == 2 and "the following arguments are required" in err and "Traceback" not in err


def test_view_writes_a_page(saved, tmp_path):
  a, _ = saved
  page = tmp_path / "maps.html"
  rc, out, err = run(["view", str(a), "-o", str(page)])
  assert rc == 0, err
  assert page.is_file() and page.stat().st_size > 3_000_000, "plotly.js is embedded"
  assert out.startswith(f"wrote {page}") and "hand 'shadow' at the best pose" in out
  text = page.read_text()
  assert "hand (best-FtM pose)" in text and "THJ5" in text and "FFJ1" in text
  before = page.read_bytes()
  rc, _, err = run(["view", str(a / "index.npz"), "-o", str(page)])
  assert_usage_error(rc, err, "--force", str(page))
  assert page.read_bytes() == before
  rc, out, err = run(["view", str(a / "index.npz"), "-o", str(page), "--force", "--no-hand",
                      "--metric", "jli", "--lod", "surface", "--title", "index only"])
  assert rc == 0, err
  text = page.read_text()
  assert "index only" in text and "hand (best" not in text and "surface voxels" in text


def test_view_orders_fingers_like_the_hand(saved, tmp_path):
  a, _ = saved
  page = tmp_path / "maps.html"
  rc, _, err = run(["view", str(a / "thumb.npz"), str(a / "index.npz"), "-o", str(page)])
  assert rc == 0, err
  text = page.read_text()
  assert text.index('"name": "thumb"') < text.index('"name": "index"'), "the hand's order"


@pytest.mark.parametrize("case", ["missing", "directory", "not_a_map", "empty_dir", "twice",
                                  "lod_word", "lod_one", "out_dir", "out_under_file",
                                  "out_unwritable", "hand_and_no_hand", "bad_hand"])
def test_view_errors(saved, tmp_path, case):
  a, _ = saved
  page = tmp_path / "page.html"
  (tmp_path / "empty").mkdir()
  (tmp_path / "junk.npz").write_text("not a map")
  (tmp_path / "file").write_text("keep")
  argv, words = {
      "missing": ([str(tmp_path / "none.npz")], ["none.npz", "not found"]),
      "directory": ([str(tmp_path)], ["junk.npz", "not an ftm_jax map"]),
      "not_a_map": ([str(tmp_path / "junk.npz")], ["junk.npz"]),
      "empty_dir": ([str(tmp_path / "empty")], ["no .npz"]),
      "twice": ([str(a / "index.npz"), str(a)], ["'index' given twice"]),
      "lod_word": ([str(a), "--lod", "fast"], ["--lod", "level of detail", "fast"]),
      "lod_one": ([str(a), "--lod", "1"], ["stride must be >= 2"]),
      "out_dir": ([str(a), "-o", str(tmp_path)], ["is a directory"]),
      "out_under_file": ([str(a), "-o", str(tmp_path / "file" / "p.html")], ["not a directory"]),
      "out_unwritable": ([str(a), "-o", "/proc/ftm_jax_view_test.html"], ["cannot write"]),
      "hand_and_no_hand": ([str(a), "--hand", "shadow", "--no-hand"], ["--no-hand"]),
      "bad_hand": ([str(a), "--hand", str(tmp_path / "nohand.toml")], ["nohand.toml"]),
  }[case]
  if "-o" not in argv:
    argv = argv + ["-o", str(page)]
  rc, _, err = run(["view"] + argv)
  assert_usage_error(rc, err, *words)
  assert not page.exists() and (tmp_path / "file").read_text() == "keep"


def test_view_without_plotly_says_what_to_install(saved, tmp_path, monkeypatch):
  a, _ = saved
  gone = ("plotly.", "ftm_jax.io.view", "ftm_jax.io.compare")
  for name in [m for m in sys.modules if m == "plotly" or m.startswith(gone)]:
    monkeypatch.delitem(sys.modules, name)
  import ftm_jax.io
  for name in ("view", "compare"):  # "from ftm_jax.io import view" would find the attribute
    monkeypatch.delattr(ftm_jax.io, name, raising=False)
  monkeypatch.setitem(sys.modules, "plotly", None)  # "import plotly" now raises ImportError
  for command in (["view", str(a)], ["compare", str(a), str(a)]):
    rc, _, err = run(command + ["-o", str(tmp_path / "p.html")])
    assert_usage_error(rc, err, "pip install 'ftm_jax[view]'")
  assert not (tmp_path / "p.html").exists()


def test_compare_writes_a_report(saved, tmp_path):
  a, b = saved
  page = tmp_path / "report.html"
  rc, out, err = run(["compare", str(a), str(b), "-o", str(page), "--labels", "paper,stronger"])
  assert rc == 0, err
  assert page.is_file() and out.startswith(f"wrote {page}")
  lines = out.splitlines()
  index = next(l for l in lines if l.strip().startswith("index"))
  thumb = next(l for l in lines if l.strip().startswith("thumb"))
  assert "stronger higher on 100.0 %" in index and "median +0 N" in thumb
  text = page.read_text()
  assert "paper vs stronger" in text and "Per-finger statistics" in text and "ftm-diff" in text
  rc, _, err = run(["compare", str(a), str(b), "-o", str(page)])
  assert_usage_error(rc, err, "--force")


@pytest.mark.parametrize("case", ["missing_b", "no_common", "labels", "lod", "out_dir"])
def test_compare_errors(saved, tmp_path, case):
  a, b = saved
  page = tmp_path / "r.html"
  argv, words = {
      "missing_b": ([str(a), str(tmp_path / "nothing")], ["nothing", "not found"]),
      "no_common": ([str(a / "index.npz"), str(b / "thumb.npz")], ["no finger in common"]),
      "labels": ([str(a), str(b), "--labels", "only-one"], ["--labels"]),
      "lod": ([str(a), str(b), "--lod", "0"], ["stride"]),
      "out_dir": ([str(a), str(b), "-o", str(tmp_path)], ["is a directory"]),
  }[case]
  if "-o" not in argv:
    argv = argv + ["-o", str(page)]
  rc, _, err = run(["compare"] + argv)
  assert_usage_error(rc, err, *words)
  assert not page.exists()


def test_view_and_compare_real_maps(small_maps, tmp_path):
  """The session's whole-hand maps (built by build_map; their metadata names the hand spec)."""
  d = tmp_path / "maps"
  for m in small_maps.values():
    m.save(d / f"{m.finger}.npz")
  rc, out, err = run(["view", str(d), "-o", str(tmp_path / "v.html")])
  assert rc == 0, err
  total = sum(m.num_reachable for m in small_maps.values())
  assert f"{total:,} of {total:,} reachable voxels" in out
  rc, out, err = run(["compare", str(d), str(d / "index.npz"), "-o", str(tmp_path / "c.html")])
  assert rc == 0, err
  assert "only in A" in out and "median +0 N" in out


def test_view_of_maps_whose_hand_is_gone(toy_maps, tmp_path):
  """Maps naming a hand that cannot be found: the error says how to go on; --no-hand draws none."""
  for m in toy_maps(hand="a_hand_elsewhere").values():
    m.save(tmp_path / "maps" / f"{m.finger}.npz")
  page = tmp_path / "p.html"
  rc, _, err = run(["view", str(tmp_path / "maps"), "-o", str(page)])
  assert_usage_error(rc, err, "cannot find the hand", "--hand SPEC", "--no-hand")
  rc, out, err = run(["view", str(tmp_path / "maps"), "-o", str(page), "--no-hand"])
  assert rc == 0 and page.is_file() and "hand '" not in out, err
