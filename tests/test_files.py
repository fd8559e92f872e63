"""ftm_jax.files: atomic writes and all-or-nothing output sets, under failures and Ctrl-C.

Every test lists the directory afterwards: no temporary file or staging directory may be left, and a
file that existed must hold exactly its old bytes.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from ftm_jax import files


def listing(d: Path) -> dict:
  """Every file under ``d`` (hidden ones included) -> its bytes; directories -> None."""
  return {p.relative_to(d).as_posix(): (p.read_bytes() if p.is_file() else None)
          for p in sorted(d.rglob("*"))}


def test_atomic_write_replaces_the_file_whole(tmp_path):
  p = tmp_path / "a.txt"
  files.write_text(p, "old")
  assert files.write_text(p, "new") == p
  assert listing(tmp_path) == {"a.txt": b"new"}


def test_new_files_get_the_usual_permissions(tmp_path):
  """0666 less the umask, as open() gives (a bare mkstemp would make them 0600)."""
  umask = os.umask(0)
  os.umask(umask)
  p = files.write_bytes(tmp_path / "b.bin", b"x")
  assert p.stat().st_mode & 0o777 == 0o666 & ~umask


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, exc):
  p = tmp_path / "a.txt"
  p.write_text("old")
  with pytest.raises(exc):
    with files.atomic_open(p, "w") as fh:
      fh.write("half of the new")
      raise exc()
  assert listing(tmp_path) == {"a.txt": b"old"}


def test_no_overwrite_refuses_and_keeps_the_file(tmp_path):
  p = tmp_path / "a.txt"
  p.write_text("old")
  with pytest.raises(FileExistsError) as e:
    files.write_text(p, "new", overwrite=False)
  assert e.value.filename == str(p)
  assert listing(tmp_path) == {"a.txt": b"old"}


def test_no_overwrite_loses_a_race_cleanly(tmp_path):
  """A file that appears while the body runs is not replaced (the final step links, it does not
  rename over), and the temporary is removed."""
  p = tmp_path / "a.txt"
  with pytest.raises(FileExistsError):
    with files.atomic_open(p, "w", overwrite=False) as fh:
      fh.write("mine")
      p.write_text("theirs")
  assert listing(tmp_path) == {"a.txt": b"theirs"}


def test_writable_dir_problem(tmp_path):
  f = tmp_path / "file"
  f.write_text("x")
  assert files.writable_dir_problem(tmp_path) is None
  assert files.writable_dir_problem(tmp_path / "new" / "deeper") is None
  assert "not a directory" in files.writable_dir_problem(f)
  assert "is a file" in files.writable_dir_problem(f / "sub")
  if Path("/proc/self").is_dir():  # a file system where even root cannot create files
    assert "cannot create files in /proc" in files.writable_dir_problem("/proc/ftm-jax-test/sub")
  assert listing(tmp_path) == {"file": b"x"}, "the checks leave nothing behind"


def test_outputs_commit_all_together(tmp_path):
  out = tmp_path / "out"
  with files.Outputs(out, ["a.txt", "sub/b.txt"]) as o:
    files.write_text(o.stage("a.txt"), "A")
    files.write_text(o.stage("sub/b.txt"), "B")
    assert not (out / "a.txt").exists(), "nothing in place before the block ends"
  assert listing(out) == {"a.txt": b"A", "sub": None, "sub/b.txt": b"B"}


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_outputs_failure_in_the_block_leaves_nothing(tmp_path, exc):
  out = tmp_path / "new" / "out"
  with pytest.raises(exc):
    with files.Outputs(out, ["a.txt", "b.txt"]) as o:
      files.write_text(o.stage("a.txt"), "A")
      raise exc()
  assert listing(tmp_path) == {}, "the directories the transaction made are gone too"


def test_outputs_refuse_existing_files_up_front(tmp_path):
  (tmp_path / "b.txt").write_text("old")
  with pytest.raises(FileExistsError) as e:
    with files.Outputs(tmp_path, ["a.txt", "b.txt"]):
      raise AssertionError("the block must not run")
  assert e.value.existing == [tmp_path / "b.txt"]


def test_outputs_missing_file_fails_the_commit(tmp_path):
  with pytest.raises(FileNotFoundError):
    with files.Outputs(tmp_path / "o", ["a.txt", "b.txt"]) as o:
      files.write_text(o.stage("a.txt"), "A")
  assert listing(tmp_path) == {}


@pytest.mark.parametrize("fail_at", [1, 2, 3, 4])
@pytest.mark.parametrize("exc", [OSError, KeyboardInterrupt])
def test_outputs_interrupted_commit_is_rolled_back(tmp_path, monkeypatch, fail_at, exc):
  """An interruption at any rename of the commit puts back what was there (the replaced file's old
  bytes included) and removes what was new."""
  out = tmp_path / "out"
  out.mkdir()
  (out / "b.txt").write_text("old b")
  before = listing(out)
  real, calls = os.replace, []

  def replace(src, dst):
    calls.append(dst)
    if len(calls) == fail_at:
      raise exc()
    real(src, dst)

  with pytest.raises(exc):
    with files.Outputs(out, ["a.txt", "b.txt", "c.txt"], overwrite=True) as o:
      for n in ("a.txt", "b.txt", "c.txt"):
        files.write_text(o.stage(n), n.upper())
      # the commit's renames, in order: a; b -> backup, b; c
      monkeypatch.setattr(files.os, "replace", replace)
  monkeypatch.undo()
  assert len(calls) >= fail_at, "the failure happened in the commit"
  assert listing(out) == before
  # and without the failure the commit does what it should
  with files.Outputs(out, ["a.txt", "b.txt"], overwrite=True) as o:
    files.write_text(o.stage("a.txt"), "A")
    files.write_text(o.stage("b.txt"), "B")
  assert listing(out) == {"a.txt": b"A", "b.txt": b"B"}


def test_outputs_discard(tmp_path):
  with files.Outputs(tmp_path, ["a.txt", "b.png"]) as o:
    files.write_text(o.stage("a.txt"), "A")
    o.discard("b.png")
  assert listing(tmp_path) == {"a.txt": b"A"}


def test_outputs_names_stay_inside(tmp_path):
  for bad in ("../x", "/abs"):
    with pytest.raises(ValueError):
      files.Outputs(tmp_path, [bad])
