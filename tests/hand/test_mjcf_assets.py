"""Mesh files an MJCF refers to are checked before MuJoCo compiles it: a Git LFS pointer (the text
file left where ``git lfs`` did not fetch the mesh) or a missing file is an FtmError naming the
MJCF, the mesh and the file, instead of MuJoCo's message about the mesh's contents ("at least 4
vertices required" for an OBJ, "number of faces should be between 1 and 200000" for an STL)."""

from __future__ import annotations

import json

import mujoco
import pytest

from ftm_jax.errors import FtmError
from ftm_jax.hand import mjcf_assets
from ftm_jax.hand.model import load_hand
from hand_testlib import BUNDLED_XML

POINTER = ("version https://git-lfs.github.com/spec/v1\n"
           "oid sha256:4d7a214614ab2935c943f9e0ff69d22eadbb8f32b1258daaa5e2ca24d17e2393\n"
           "size 81234\n")
CUBE_OBJ = "\n".join([f"v {x} {y} {z}" for x in (0, 1) for y in (0, 1) for z in (0, 1)]
                     + ["f 1 2 4 3", "f 5 7 8 6", "f 1 5 6 2", "f 3 4 8 7", "f 1 3 7 5",
                        "f 2 6 8 4"]) + "\n"


def model_with_meshes(tmp_path, files: dict, meshdir="meshes", include=False):
  """An MJCF whose <asset> has one mesh per entry of ``files`` (mesh name -> file text or None for a
  missing file), under <compiler meshdir>; with ``include``, the assets sit in an included file."""
  (tmp_path / meshdir).mkdir(exist_ok=True)
  assets = []
  for name, text in files.items():
    if text is not None:
      (tmp_path / meshdir / f"{name}.obj").write_text(text)
    assets.append(f'<mesh name="{name}" file="{name}.obj"/>')
  geoms = "".join(f'<geom type="mesh" mesh="{n}"/>' for n in files)
  asset_xml = "<asset>" + "".join(assets) + "</asset>"
  if include:
    (tmp_path / "assets.xml").write_text(f"<mujoco>{asset_xml}</mujoco>")
    asset_xml = '<include file="assets.xml"/>'
  xml = tmp_path / "hand.xml"
  xml.write_text(f'<mujoco><compiler meshdir="{meshdir}"/>{asset_xml}<worldbody><body name="b">'
                 f'<joint name="j"/>{geoms}</body></worldbody></mujoco>')
  return xml


def test_lfs_pointer_is_named(tmp_path):
  xml = model_with_meshes(tmp_path, {"cube": CUBE_OBJ, "palm": POINTER})
  with pytest.raises(ValueError, match="vertices"):  # what MuJoCo alone says
    mujoco.MjModel.from_xml_path(str(xml))
  with pytest.raises(FtmError) as e:
    mjcf_assets.check_mesh_files(xml)
  msg = str(e.value)
  assert e.value.source == str(xml) and str(xml) in msg
  assert "'palm'" in msg and str(tmp_path / "meshes" / "palm.obj") in msg
  assert "Git LFS pointer" in msg and "git lfs pull" in msg


def test_missing_mesh_and_the_list_of_problems(tmp_path):
  xml = model_with_meshes(tmp_path, {"a": POINTER, "b": None, "c": CUBE_OBJ}, include=True)
  probs = mjcf_assets.mesh_file_problems(xml)
  assert [(p.mesh, p.problem) for p in probs] == [("a", "lfs-pointer"), ("b", "missing")]
  with pytest.raises(FtmError, match="1 more mesh file"):
    mjcf_assets.check_mesh_files(xml)
  ok = tmp_path / "ok"
  ok.mkdir()
  good = model_with_meshes(ok, {"c": CUBE_OBJ})
  assert mjcf_assets.mesh_file_problems(good) == []
  mujoco.MjModel.from_xml_path(str(good))  # control: a real mesh compiles
  assert mjcf_assets.mesh_file_problems(BUNDLED_XML) == []


def test_load_hand_leaves_out_an_unusable_mesh_with_a_warning(tmp_path):
  """Through a hand spec: a mesh whose file is an LFS pointer and whose geom carries no mass is left
  out; the warning names the spec, the mesh and the file, and the hand equals the mesh-free one."""
  src = BUNDLED_XML.read_text(encoding="utf-8")
  assert "<asset>" not in src
  xml = tmp_path / "hand.xml"
  (tmp_path / "meshes").mkdir()
  (tmp_path / "meshes" / "ffdistal.obj").write_text(POINTER)
  xml.write_text(src.replace("<worldbody>", '<compiler meshdir="meshes"/><asset><mesh '
                             'name="ffdistal_mesh" file="ffdistal.obj"/></asset><worldbody>'
                             '<body name="decor" pos="0 0 -1"><geom type="mesh" '
                             'mesh="ffdistal_mesh" mass="0"/></body>', 1))
  spec = tmp_path / "hand.toml"
  text = (BUNDLED_XML.with_suffix(".toml")).read_text(encoding="utf-8")
  spec.write_text(text.replace('mjcf = "shadow_hand.xml"', f"mjcf = {json.dumps(str(xml))}"))
  with pytest.warns(mjcf_assets.MeshFileWarning) as rec:
    hand = load_hand(spec)
  msg = str(rec[0].message)
  assert str(spec) in msg and "'ffdistal_mesh'" in msg and "ffdistal.obj" in msg
  assert "Git LFS pointer" in msg and "vertices" not in msg
  ref = load_hand(BUNDLED_XML.with_suffix(".toml"))
  assert hand.mj_model.nbody == ref.mj_model.nbody + 1 and hand.mj_model.ngeom == ref.mj_model.ngeom


def test_a_mass_that_depends_on_a_missing_mesh_is_an_error_naming_the_body(tmp_path):
  xml = model_with_meshes(tmp_path, {"cube": CUBE_OBJ, "palm": POINTER})
  with pytest.raises(FtmError) as e:
    mjcf_assets.compile_model(xml)
  msg = str(e.value)
  assert "body 'b'" in msg and "'palm'" in msg and "Git LFS pointer" in msg and "<inertial>" in msg
  # the same body with its own <inertial> loads, without the mesh, and warns
  xml.write_text(xml.read_text().replace('<joint name="j"/>',
                                         '<inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>'
                                         '<joint name="j"/>'))
  with pytest.warns(mjcf_assets.MeshFileWarning, match="'palm'"):
    model, bad = mjcf_assets.compile_model(xml)
  assert [b.mesh for b in bad] == ["palm"] and model.nmesh == 1 and model.ngeom == 1
  assert model.body_mass[1] == pytest.approx(1.0)
