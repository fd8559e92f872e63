"""Writes that cannot half-happen: every file ftm_jax writes goes through here.

:func:`atomic_open` writes to a temporary file beside the target (same directory, so the same file
system), flushes and fsyncs it, and renames it over the target only once the body has finished; on
any failure, KeyboardInterrupt included, the temporary is removed and the target is as it was. A
reader therefore sees the old file or the whole new one, never a part.

:class:`Outputs` does the same for a set of files (a command's outputs): they are written into a
staging directory inside the output directory, and moved into place only when every one exists. If
that fails or is interrupted, the files already moved are taken back (an overwritten file is put
back), the staging directory and every directory the transaction created are removed, so the output
directory holds exactly what it held before.

Layer 0 (no other ftm_jax module): failures are plain ``OSError`` s naming the file
(``FileExistsError`` for a target that exists and may not be replaced); callers turn them into
:class:`ftm_jax.errors.FtmError`.
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
import shutil
from pathlib import Path

#: Prefix of every temporary file and staging directory (so they are recognisable if a process is
#: killed outright, which no code can clean up after).
TEMP_PREFIX = ".ftm-jax-tmp-"


def _fsync_dir(directory: Path) -> None:
  """Make a rename in ``directory`` durable (a no-op where directories cannot be opened)."""
  try:
    fd = os.open(directory, os.O_RDONLY)
  except OSError:
    return
  try:
    os.fsync(fd)
  except OSError:
    pass
  finally:
    os.close(fd)


def _create_temp(directory: Path, name: str) -> tuple[int, Path]:
  """A new empty file in ``directory`` (mode 0666 less the umask, like any new file)."""
  for _ in range(100):
    tmp = directory / f"{TEMP_PREFIX}{secrets.token_hex(4)}-{name}"
    try:
      return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), tmp
    except FileExistsError:
      continue
  raise FileExistsError(errno.EEXIST, "no free temporary file name", str(directory))


def _place(tmp: Path, path: Path, overwrite: bool) -> None:
  """Move the finished temporary onto ``path``; without ``overwrite``, never replace a file."""
  if overwrite:
    os.replace(tmp, path)
  else:
    try:
      os.link(tmp, path)  # fails if path exists: no window between a check and the write
    except FileExistsError:
      raise FileExistsError(errno.EEXIST, "file exists", str(path)) from None
    except OSError:  # a file system without hard links
      if path.exists():
        raise FileExistsError(errno.EEXIST, "file exists", str(path)) from None
      os.replace(tmp, path)
    else:
      os.unlink(tmp)
  _fsync_dir(path.parent)


@contextlib.contextmanager
def atomic_open(path, mode: str = "wb", *, overwrite: bool = True, encoding: str | None = None):
  """Open a file for writing that appears at ``path`` only once the ``with`` body has finished.

  Args:
    path: the target file; its directory must exist.
    mode: ``"wb"`` (bytes) or ``"w"`` (text).
    overwrite: replace an existing ``path``; if False and ``path`` exists, raise FileExistsError
      and leave it untouched.
    encoding: text encoding for ``mode="w"`` (default UTF-8).

  Yields:
    The open file object (of the temporary file).

  Raises:
    FileExistsError: ``path`` exists and ``overwrite`` is False.
    OSError: the directory is missing or not writable, the disk is full, ...
  """
  if mode not in ("wb", "w"):
    raise ValueError(f"mode must be 'wb' or 'w', got {mode!r}")
  path = Path(path)
  if not overwrite and path.exists():
    raise FileExistsError(errno.EEXIST, "file exists", str(path))
  fd, tmp = _create_temp(path.parent, path.name)
  try:
    with os.fdopen(fd, mode, **({} if mode == "wb" else {"encoding": encoding or "utf-8"})) as fh:
      yield fh
      fh.flush()
      os.fsync(fh.fileno())
    _place(tmp, path, overwrite)
  except BaseException:
    with contextlib.suppress(OSError):
      os.unlink(tmp)
    raise


def write_bytes(path, data: bytes, *, overwrite: bool = True) -> Path:
  """Write ``data`` to ``path`` atomically (:func:`atomic_open`).

  Args:
    path: the target file.
    data: its contents.
    overwrite: replace an existing file (else FileExistsError).

  Returns:
    The path written.
  """
  with atomic_open(path, "wb", overwrite=overwrite) as fh:
    fh.write(data)
  return Path(path)


def write_text(path, text: str, *, overwrite: bool = True) -> Path:
  """Write ``text`` (UTF-8) to ``path`` atomically (:func:`atomic_open`).

  Args:
    path: the target file.
    text: its contents.
    overwrite: replace an existing file (else FileExistsError).

  Returns:
    The path written.
  """
  with atomic_open(path, "w", overwrite=overwrite) as fh:
    fh.write(text)
  return Path(path)


def first_existing_ancestor(path) -> Path:
  """``path`` itself if it exists, else its nearest existing parent (``Path('.')`` at worst)."""
  p = Path(path)
  while not p.exists() and p != p.parent:
    p = p.parent
  return p


def writable_dir_problem(directory) -> str | None:
  """Why files cannot be created in ``directory`` (created first where it does not exist), or None.

  Checks, without creating anything that stays: the nearest existing ancestor is a directory and a
  file can be made in it (a probe file, removed at once: permission bits do not stop root, a
  read-only or virtual file system does).

  Args:
    directory: the output directory.

  Returns:
    None if it can be written, else a short reason naming the path at fault.
  """
  d = Path(directory)
  if d.exists() and not d.is_dir():
    return f"{d} exists and is not a directory"
  base = first_existing_ancestor(d)
  if not base.is_dir():
    return f"{base} is a file, not a directory, so {d} cannot be created"
  try:
    fd, tmp = _create_temp(base, "probe")
  except OSError as e:
    return f"cannot create files in {base}: {e.strerror or e}"
  os.close(fd)
  with contextlib.suppress(OSError):
    os.unlink(tmp)
  return None


class Outputs:
  """A set of output files written all together or not at all.

  ``with Outputs(directory, names, overwrite=...) as out:`` checks up front that no named file
  exists (unless ``overwrite``); inside the block write each file to ``out.stage(name)`` (a path in
  a staging directory created on first use); when the block ends normally, :meth:`commit` moves
  every staged file into place. On an exception or KeyboardInterrupt in the block or the commit,
  nothing is left: staged files and directories created by the transaction are removed and files
  already moved are taken back (replaced ones restored).

  Args:
    directory: the output directory (created on commit if needed).
    names: the files the command will write, relative to ``directory`` (may contain ``/``).
    overwrite: allow replacing existing files.

  Raises:
    FileExistsError: (on entry) a named file exists and ``overwrite`` is False; its ``filename`` is
      the first such file and ``existing`` lists all.
  """

  def __init__(self, directory, names, *, overwrite: bool = False):
    self.directory = Path(directory)
    self.names = [Path(n) for n in names]
    for n in self.names:
      if n.is_absolute() or ".." in n.parts:
        raise ValueError(f"output names must be relative to the directory, got {n}")
    self.overwrite = overwrite
    self.targets = [self.directory / n for n in self.names]
    self._staging: Path | None = None
    self._created: list[Path] = []  # directories this transaction made, outermost first
    self.committed = False

  def existing(self) -> list[Path]:
    """The target files that exist now."""
    return [t for t in self.targets if t.exists() or t.is_symlink()]

  def _mkdirs(self, d: Path) -> None:
    missing = []
    p = d
    while not p.exists():
      missing.append(p)
      p = p.parent
    for p in reversed(missing):
      p.mkdir()
      self._created.append(p)

  def stage(self, name) -> Path:
    """The path to write output ``name`` to (in the staging directory; its parents exist).

    Args:
      name: one of the names given to the constructor.

    Returns:
      The staging path.
    """
    name = Path(name)
    if name not in self.names:
      raise ValueError(f"{name} is not one of the declared outputs {[str(n) for n in self.names]}")
    if self._staging is None:
      self._mkdirs(self.directory)
      for _ in range(100):
        staging = self.directory / f"{TEMP_PREFIX}{secrets.token_hex(4)}"
        try:
          staging.mkdir()
        except FileExistsError:
          continue
        self._staging = staging
        break
      else:
        raise FileExistsError(errno.EEXIST, "no free staging directory name", str(self.directory))
    p = self._staging / name
    p.parent.mkdir(parents=True, exist_ok=True)
    return p

  def discard(self, name) -> None:
    """Drop a declared output that the command turned out not to write (it is not committed).

    Args:
      name: one of the declared names.
    """
    name = Path(name)
    k = self.names.index(name)
    del self.names[k], self.targets[k]
    if self._staging is not None:
      with contextlib.suppress(OSError):
        (self._staging / name).unlink()

  def commit(self) -> list[Path]:
    """Move every staged file into place (all must exist), restoring everything on failure.

    Returns:
      The target paths, in the order declared.

    Raises:
      FileNotFoundError: an output was not written.
      FileExistsError: a target appeared meanwhile and ``overwrite`` is False.
    """
    staged = [None if self._staging is None else self._staging / n for n in self.names]
    for n, s in zip(self.names, staged):
      if s is None or not s.is_file():
        raise FileNotFoundError(errno.ENOENT, "output was not written", str(self.directory / n))
    backup = self._staging / (TEMP_PREFIX + "replaced")
    done = []  # (target, staged file, where the replaced file was put or None), before each move
    try:
      for k, (target, src) in enumerate(zip(self.targets, staged)):
        self._mkdirs(target.parent)
        old = None
        if target.exists() or target.is_symlink():
          if not self.overwrite:
            raise FileExistsError(errno.EEXIST, "file exists", str(target))
          old = backup / str(k)
          old.parent.mkdir(exist_ok=True)
        done.append((target, src, old))
        if old is not None:
          os.replace(target, old)
        os.replace(src, target)
    except BaseException:
      # the staged file's absence says whether it was moved, wherever the interruption fell
      for target, src, old in reversed(done):
        with contextlib.suppress(OSError):
          if not src.exists() and (target.exists() or target.is_symlink()):
            os.unlink(target)
          if old is not None and old.exists():
            os.replace(old, target)
      raise
    self.committed = True
    for d in {t.parent for t in self.targets}:
      _fsync_dir(d)
    return list(self.targets)

  def cleanup(self) -> None:
    """Remove the staging directory and, unless committed, the directories this transaction made."""
    if self._staging is not None:
      shutil.rmtree(self._staging, ignore_errors=True)
      self._staging = None
    if not self.committed:
      for d in reversed(self._created):
        with contextlib.suppress(OSError):
          d.rmdir()  # only if empty: never removes anything this transaction did not make
    self._created = []

  def __enter__(self) -> "Outputs":
    existing = self.existing()
    if existing and not self.overwrite:
      e = FileExistsError(errno.EEXIST, "file exists", str(existing[0]))
      e.existing = existing
      raise e
    return self

  def __exit__(self, exc_type, exc, tb) -> bool:
    try:
      if exc_type is None:
        self.commit()
    finally:
      self.cleanup()
    return False
