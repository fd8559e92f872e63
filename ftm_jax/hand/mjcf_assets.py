"""The files an MJCF model refers to, checked before MuJoCo compiles it.

A mesh file that is missing, or that is a Git LFS pointer (the small text file Git leaves in place
of a large file when ``git lfs`` has not fetched it: ``version https://git-lfs.github.com/spec/v1``,
an oid and a size), makes MuJoCo fail with a message about the mesh's contents ("at least 4 vertices
required", "could not open file") that does not say why. :func:`mesh_file_problems` lists every
such mesh; :func:`check_mesh_files` raises :class:`~ftm_jax.errors.FtmError` naming the MJCF, the
mesh and its file.

File names resolve as MuJoCo resolves them: relative to the main model file's directory, through the
last ``<compiler meshdir=...>`` (or ``assetdir``) when one is given; ``<include file=...>`` is
followed (relative to the main file's directory).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import NamedTuple

from ftm_jax.errors import FtmError

#: How every Git LFS pointer file begins (the LFS specification's first line).
LFS_POINTER_PREFIX = b"version https://git-lfs"
#: A pointer is a few lines of text; anything longer than this is not one.
LFS_POINTER_MAX_BYTES = 1024


class MeshFileProblem(NamedTuple):
  """A mesh whose file MuJoCo cannot use.

  Attributes:
    mesh: the mesh's name (its ``name``, else the file name without extension, as MuJoCo names it).
    file: the resolved file path.
    problem: ``"missing"`` or ``"lfs-pointer"``.
  """
  mesh: str
  file: Path
  problem: str

  def describe(self) -> str:
    """One phrase for an error message."""
    if self.problem == "lfs-pointer":
      return (f"mesh {self.mesh!r}: {self.file} is a Git LFS pointer, not the mesh itself (run "
              "`git lfs pull` in its repository to fetch it)")
    return f"mesh {self.mesh!r}: {self.file} is missing"


def is_lfs_pointer(path) -> bool:
  """True if ``path`` is a small file that starts like a Git LFS pointer."""
  p = Path(path)
  try:
    if p.stat().st_size > LFS_POINTER_MAX_BYTES:
      return False
    with open(p, "rb") as fh:
      return fh.read(len(LFS_POINTER_PREFIX)) == LFS_POINTER_PREFIX
  except OSError:
    return False


def _elements(path: Path, root_dir: Path, seen: set):
  """Every element of the model file and the files it includes, in document order."""
  key = path.resolve()
  if key in seen:
    return
  seen.add(key)
  try:
    tree = ET.parse(path)
  except (ET.ParseError, OSError):
    return  # MuJoCo reports unreadable XML itself, with its parser's message
  for el in tree.getroot().iter():
    yield el
    if el.tag == "include" and el.get("file"):
      inc = Path(el.get("file"))
      yield from _elements(inc if inc.is_absolute() else root_dir / inc, root_dir, seen)


def mesh_file_problems(mjcf) -> list[MeshFileProblem]:
  """The meshes of an MJCF model whose files are missing or are Git LFS pointers.

  Args:
    mjcf: the main MJCF file.

  Returns:
    One :class:`MeshFileProblem` per such mesh, in document order (empty if all are present, or if
    the XML cannot be parsed: MuJoCo then reports that).
  """
  mjcf = Path(mjcf)
  root_dir = mjcf.resolve().parent
  elements = list(_elements(mjcf, root_dir, set()))
  meshdir = None
  for el in elements:
    if el.tag == "compiler":
      meshdir = el.get("meshdir", el.get("assetdir", meshdir))
  base = root_dir if meshdir is None else root_dir / meshdir
  out = []
  for el in elements:
    if el.tag != "mesh" or not el.get("file"):
      continue
    name = el.get("file")
    file = Path(name) if Path(name).is_absolute() else base / name
    mesh = el.get("name") or Path(name).stem
    if not file.is_file():
      out.append(MeshFileProblem(mesh, file, "missing"))
    elif is_lfs_pointer(file):
      out.append(MeshFileProblem(mesh, file, "lfs-pointer"))
  return out


def check_mesh_files(mjcf) -> None:
  """Raise unless every mesh file of the MJCF model is present and not a Git LFS pointer.

  Args:
    mjcf: the main MJCF file.

  Raises:
    FtmError: naming the MJCF, the first bad mesh and its file (and how many others there are).
  """
  bad = mesh_file_problems(mjcf)
  if bad:
    more = f" ({len(bad) - 1} more mesh file(s) like it)" if len(bad) > 1 else ""
    raise FtmError(bad[0].describe() + more, source=mjcf, field="mesh")
