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

import contextlib
import math
import warnings

import mujoco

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


class MeshFileWarning(UserWarning):
  """An MJCF model was loaded without the mesh geoms whose files are missing or are LFS pointers."""


@contextlib.contextmanager
def _mujoco_errors(mjcf, where):
  """MuJoCo's load and compile errors (ValueError with the parser's message) as one FtmError."""
  try:
    yield
  except FtmError:
    raise
  except Exception as e:
    raise FtmError(f"MuJoCo cannot load the MJCF {mjcf}: {e}", source=where, field="mjcf") from None


def model_spec(mjcf, *, source=None) -> tuple[mujoco.MjSpec, list[MeshFileProblem]]:
  """The model as a ``mujoco.MjSpec`` (to add to it before compiling, as the grasp scene does),
  with the meshes :func:`compile_model` leaves out removed, by the same rules.

  Args:
    mjcf: the MJCF (or URDF) file.
    source: the file to name in messages (default: the MJCF).

  Returns:
    ``(spec, problems)``: the spec and the meshes left out (no warning is issued here).

  Raises:
    FtmError: a body's mass depends on a left-out mesh, or MuJoCo cannot load the model.
  """
  mjcf = Path(mjcf)
  where = source or mjcf
  bad = mesh_file_problems(mjcf)
  with _mujoco_errors(mjcf, where):
    spec = mujoco.MjSpec.from_file(str(mjcf))
    names = {b.mesh for b in bad}
    for geom in list(spec.geoms):
      if geom.type != mujoco.mjtGeom.mjGEOM_MESH or geom.meshname not in names:
        continue
      body = geom.parent
      mass = geom.mass if not math.isnan(geom.mass) else None
      weighs = (mass is not None and mass > 0) or (mass is None and geom.density > 0)
      if weighs and not body.explicitinertial:
        problem = next(b for b in bad if b.mesh == geom.meshname)
        raise FtmError(f"body {body.name!r} takes its mass from mesh {geom.meshname!r}, and "
                       f"{problem.file} is {'a Git LFS pointer' if problem.problem == 'lfs-pointer' else 'missing'}: "
                       "its inertia cannot be computed (fetch the mesh, or give the body an "
                       "<inertial>)", source=where, field="mesh")
      spec.delete(geom)
    for mesh in list(spec.meshes):
      if mesh.name in names or Path(mesh.file).stem in names:
        spec.delete(mesh)
  return spec, bad


def compile_model(mjcf, *, source=None) -> tuple[mujoco.MjModel, list[MeshFileProblem]]:
  """Compile an MJCF model; meshes whose files are missing or are Git LFS pointers are left out.

  Such a mesh, and every geom that uses it, is removed before compiling (through ``mujoco.MjSpec``)
  and a :class:`MeshFileWarning` names them, unless a body's mass or inertia depends on one of those
  geoms (the body has no ``<inertial>`` and the geom has mass or density): then the model cannot
  be assessed as its author made it, and an error names the body and the mesh.

  Args:
    mjcf: the MJCF (or URDF) file.
    source: the file to name in messages (default: the MJCF).

  Returns:
    ``(model, problems)``: the compiled model and the meshes left out.

  Raises:
    FtmError: a body's mass depends on a left-out mesh, or MuJoCo cannot load the model.
  """
  mjcf = Path(mjcf)
  where = source or mjcf
  if not mesh_file_problems(mjcf):
    with _mujoco_errors(mjcf, where):
      return mujoco.MjModel.from_xml_path(str(mjcf)), []
  spec, bad = model_spec(mjcf, source=source)
  with _mujoco_errors(mjcf, where):
    model = spec.compile()
  warnings.warn(f"{where}: loaded without {len(bad)} mesh(es) whose files cannot be used ("
                + "; ".join(b.describe() for b in bad[:3]) + (" ..." if len(bad) > 3 else "")
                + "): their geoms are left out (none carries a body's mass)", MeshFileWarning,
                stacklevel=3)
  return model, bad
