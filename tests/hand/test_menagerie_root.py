"""``mjcf = "menagerie:DIR/FILE.xml"`` in a hand spec: resolved under ``$FTM_JAX_MENAGERIE``, else
the source tree's ``tests/fixtures/menagerie`` (links to the mesh-free fixtures in ../shared); no
example spec shipped in the package points outside it."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from ftm_jax.errors import FtmError
from ftm_jax.hand import spec_file
from hand_testlib import MENAGERIE_XML, REPO

EXAMPLES = REPO / "assets" / "examples"
SHADOW = "menagerie:shadow_hand/right_hand.xml"


def test_source_tree_default(monkeypatch):
  monkeypatch.delenv(spec_file.MENAGERIE_ENV, raising=False)
  root = spec_file.menagerie_root()
  assert root == REPO / "tests" / "fixtures" / "menagerie"
  got = spec_file.resolve_mjcf(SHADOW, EXAMPLES / "x.toml")
  if not MENAGERIE_XML.is_file():
    pytest.skip("../shared is absent: the links dangle")
  assert got == MENAGERIE_XML.resolve()


def test_environment_variable_wins(monkeypatch, tmp_path):
  (tmp_path / "shadow_hand").mkdir()
  (tmp_path / "shadow_hand" / "right_hand.xml").write_text("<mujoco/>")
  monkeypatch.setenv(spec_file.MENAGERIE_ENV, str(tmp_path))
  assert spec_file.resolve_mjcf(SHADOW, "/anywhere/spec.toml") == \
      (tmp_path / "shadow_hand" / "right_hand.xml").resolve()
  # plain paths stay relative to the spec
  assert spec_file.resolve_mjcf("a/b.xml", tmp_path / "s.toml") == (tmp_path / "a" / "b.xml")


def test_errors_name_the_spec_and_say_what_to_set(monkeypatch, tmp_path):
  spec = tmp_path / "hand.toml"
  monkeypatch.setenv(spec_file.MENAGERIE_ENV, str(tmp_path / "nowhere"))
  with pytest.raises(FtmError) as e:
    spec_file.resolve_mjcf(SHADOW, spec)
  assert e.value.source == str(spec) and "FTM_JAX_MENAGERIE" in str(e.value)
  assert "not a directory" in str(e.value)
  monkeypatch.delenv(spec_file.MENAGERIE_ENV)
  monkeypatch.setattr(spec_file, "source_tree_menagerie", lambda: None)  # as once installed
  with pytest.raises(FtmError, match="FTM_JAX_MENAGERIE set to your mujoco_menagerie checkout"):
    spec_file.resolve_mjcf(SHADOW, spec)
  # through a whole spec: the field is mjcf
  spec.write_text(f'schema = 1\nmjcf = "{SHADOW}"\n[fingers.a]\njoints = ["j"]\n')
  with pytest.raises(FtmError) as e:
    spec_file.read_spec(spec)
  assert e.value.field == "mjcf"


def test_no_shipped_example_points_outside_the_package():
  """Every example spec's mjcf is a ``menagerie:`` path or a file under assets/ (shipped with it)."""
  specs = sorted(EXAMPLES.glob("*.toml"))
  assert len(specs) >= 5
  for p in specs:
    mjcf = tomllib.loads(p.read_text())["mjcf"]
    if mjcf.startswith(spec_file.MENAGERIE_PREFIX):
      continue
    target = (p.parent / mjcf).resolve()
    assert target.is_relative_to((REPO / "assets").resolve()), (p, mjcf)
    assert "shared" not in Path(mjcf).parts
