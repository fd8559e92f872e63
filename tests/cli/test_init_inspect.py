"""``ftm-jax init`` and ``ftm-jax inspect`` as a person uses them, checked against the models.

``init`` on the Tetheria Aero Hand (a model nobody here wrote; its fixture README lists its fingers,
joints, tip sites, couplings and actuators) finds those, writes a spec that is valid TOML and, once
the force limits the model does not state are filled in, loads; its hand frame puts the fingertips
at +X and the thumb on +Y with the palm facing -Z (checked with MuJoCo's C API); on the bundled
Shadow Hand its finger FMVs are the paper's [0, 0, -1]. ``inspect`` reports the Aero's actuation as
the README counts it (fingers: 3 joints, 2 coordinates, rank 1, underactuated; thumb: 4 joints, 3
coordinates, 3 inputs, rank 3) and the bundled hand's as fully actuated (rank m, spanning).
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import tomllib
from pathlib import Path

import mujoco
import numpy as np
import pytest

from ftm_jax import cli
from ftm_jax.hand.model import load_hand

REPO = Path(__file__).resolve().parents[2]
AERO_XML = REPO / "tests" / "fixtures" / "menagerie" / "tetheria_aero_hand_open" / "right_hand.xml"
AERO_SPEC = REPO / "assets" / "examples" / "tetheria_aero_hand.toml"
SHADOW_XML = REPO / "assets" / "mjcf" / "shadow_hand.xml"

AERO_FINGERS = {  # the fixture README's table
    "index": (["right_index_mcp_flex", "right_index_pip", "right_index_dip"], "if_tip"),
    "middle": (["right_middle_mcp_flex", "right_middle_pip", "right_middle_dip"], "mf_tip"),
    "ring": (["right_ring_mcp_flex", "right_ring_pip", "right_ring_dip"], "rf_tip"),
    "little": (["right_pinky_mcp_flex", "right_pinky_pip", "right_pinky_dip"], "pf_tip"),
    "thumb": (["right_thumb_cmc_abd", "right_thumb_cmc_flex", "right_thumb_mcp",
               "right_thumb_ip"], "th_tip"),
}


def run(argv):
  out, err = io.StringIO(), io.StringIO()
  with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
    rc = cli.main([str(a) for a in argv])
  return rc, out.getvalue(), err.getvalue()


@pytest.fixture
def aero_copy(tmp_path):
  if not AERO_XML.is_file():
    pytest.skip("../shared is absent (the Aero Hand fixture)")
  xml = tmp_path / "aero.xml"
  xml.write_text(AERO_XML.read_text())
  return xml


def fill_limits(text: str) -> str:
  """The spec with init's commented force limits given: tendons 0..40 N, joint actuators +-0.5."""
  def fill(m):
    return m.group(0).replace("# ", "", 1).replace("?", "40.0")
  text = re.sub(r"^# f_max = \[.*\]$", fill, text, flags=re.M)
  text = re.sub(r"^# f_min = \[.*\]$", lambda m: m.group(0).replace("# ", "", 1), text, flags=re.M)
  return text


def test_init_finds_the_aero_hand(aero_copy, tmp_path):
  rc, out, err = run(["init", aero_copy])
  spec = aero_copy.with_suffix(".toml")
  assert rc == 0 and err == "" and f"wrote {spec}" in out
  assert "review: give the force limits" in out
  raw = tomllib.loads(spec.read_text())
  assert raw["mjcf"] == "aero.xml" and raw["frame"]["body"] == "palm"
  assert set(raw["fingers"]) == set(AERO_FINGERS)
  for name, (joints, site) in AERO_FINGERS.items():
    f = raw["fingers"][name]
    assert f["joints"] == joints and f["tip"] == {"site": site} and f["coupling"] == "mjcf"
  text = spec.read_text()
  for dep in ("right_index_pip", "right_thumb_mcp"):  # the README's equalities
    assert f"# {dep} follow(s) the other joints by the MJCF's equality" in text
  # filled in, the spec loads; the frame is the paper's (checked with MuJoCo at qpos0)
  spec.write_text(fill_limits(text))
  with pytest.warns(UserWarning, match="underactuated"):
    hand = load_hand(spec)
  m = hand.mj_model
  d = mujoco.MjData(m)
  mujoco.mj_forward(m, d)
  rot, org = np.asarray(hand.frame_rotation), np.asarray(hand.frame_origin)
  local = lambda p: rot.T @ (p - org)
  tips = {n: local(d.site_xpos[m.site(s).id]) for n, (_, s) in AERO_FINGERS.items()}
  for n in ("index", "middle", "ring", "little"):
    assert tips[n][0] > 0.06, "fingers along +X"
  assert tips["thumb"][1] > 0.05 and tips["little"][1] < -0.05, "thumb on +Y, little on -Y"
  # the origin at the index MCP joint, to the 6 significant digits init writes
  assert np.allclose(local(d.xanchor[m.joint("right_index_mcp_flex").id]), 0, atol=1e-6)
  for n in ("index", "middle", "ring", "little"):  # flexing from straight moves the tip to -Z
    fmv = hand.finger(n).spec.fmv
    assert fmv[2] < -0.99


def test_init_on_the_bundled_hand_gives_the_papers_finger_fmvs(tmp_path):
  xml = tmp_path / "shadow.xml"
  xml.write_text(SHADOW_XML.read_text())
  out = tmp_path / "specs" / "shadow.toml"
  rc, _, err = run(["init", xml, "-o", out])
  assert rc == 0 and err == ""
  raw = tomllib.loads(out.read_text())
  assert raw["mjcf"] == "../shadow.xml"
  for n in ("index", "middle", "ring"):
    np.testing.assert_allclose(raw["fingers"][n]["fmv"], [0, 0, -1], atol=1e-4)
    assert raw["fingers"][n]["tip"] == {"site": {"index": "ff_tip", "middle": "mf_tip",
                                                 "ring": "rf_tip"}[n]}
  assert raw["fingers"]["thumb"]["joints"] == ["THJ5", "THJ4", "THJ3", "THJ2", "THJ1"]


def test_init_refuses_to_overwrite_and_bad_models(aero_copy, tmp_path):
  spec = aero_copy.with_suffix(".toml")
  spec.write_text("mine")
  rc, _, err = run(["init", aero_copy])
  assert rc == 2 and err.startswith("error: ") and str(spec) in err and "--force" in err
  assert spec.read_text() == "mine"
  rc, _, err = run(["init", aero_copy, "--force"])
  assert rc == 0 and spec.read_text().startswith("# ftm_jax hand spec written by `ftm-jax init`")
  rc, _, err = run(["init", aero_copy, "-o", aero_copy, "--force"])
  assert rc == 2 and "is the model itself" in err
  junk = tmp_path / "junk.xml"
  junk.write_text("not xml")
  rc, _, err = run(["init", junk])
  assert rc == 2 and str(junk) in err and "MuJoCo cannot load" in err and len(err.splitlines()) == 1
  flat = tmp_path / "flat.xml"
  flat.write_text("<mujoco><worldbody><body><geom size='0.1'/></body></worldbody></mujoco>")
  rc, _, err = run(["init", flat])
  assert rc == 2 and "no jointed chain" in err
  assert not (tmp_path / "junk.toml").exists() and not (tmp_path / "flat.toml").exists()


def test_init_leaves_out_a_missing_mesh_with_one_warning_line(aero_copy):
  text = aero_copy.read_text().replace(
      "<worldbody>", '<asset><mesh name="gone" file="gone.stl"/></asset><worldbody>', 1).replace(
      '<body name="palm"', '<body name="decor"><geom type="mesh" mesh="gone" mass="0"/></body>'
      '<body name="palm"', 1)
  aero_copy.write_text(text)
  rc, out, err = run(["init", aero_copy])
  assert rc == 0, err
  (line,) = err.splitlines()
  assert line.startswith("warning: ") and "'gone'" in line and "missing" in line


def test_inspect_the_aero_hand():
  if not AERO_XML.is_file():
    pytest.skip("../shared is absent (the Aero Hand fixture)")
  rc, out, err = run(["inspect", AERO_SPEC, "--json"])
  assert rc == 0 and err == "", err
  doc = json.loads(out)
  for n in ("index", "middle", "ring", "little"):
    f = doc["fingers"][n]
    assert len(f["joints"]) == 3 and len(f["coordinates"]) == 2 and len(f["inputs"]) == 1
    assert f["rank"] == 1 and f["underactuated"] and not f["positively_spanning"]
    assert f["passive"] and any("J J^T is singular" in note and "FI" in note
                                for note in f["notes"])
  t = doc["fingers"]["thumb"]
  assert (len(t["joints"]), len(t["coordinates"]), len(t["inputs"]), t["rank"]) == (4, 3, 3, 3)
  assert not t["underactuated"] and t["coordinates"] == ["right_thumb_cmc_abd",
                                                         "right_thumb_cmc_flex", "right_thumb_ip"]
  assert [i["name"] for i in t["inputs"]] == ["right_thumb_A_cmc_abd", "right_th1_A_tendon",
                                             "right_th2_A_tendon"]
  rc, text, err = run(["inspect", AERO_SPEC])
  assert rc == 0 and err == "" and text.count("UNDERACTUATED") == 4
  assert "finger thumb: 4 joints, 3 independent coordinates, 3 inputs, rank 3" in text


def test_inspect_the_bundled_hand():
  rc, out, err = run(["inspect", "shadow", "--json"])
  assert rc == 0 and err == ""
  doc = json.loads(out)
  for n, f in doc["fingers"].items():
    m = len(f["joints"])
    assert f["rank"] == m and f["positively_spanning"] and not f["underactuated"], n
    assert f["coordinates"] == f["joints"] and len(f["inputs"]) == {4: 8, 5: 10}[m]
