"""Bad hand specs: each raises ftm_jax.FtmError whose message names the spec file, the finger and the
field (where the problem has one), also for values that FingerSpec rejects.

Each bad spec is the valid two-finger spec below with one change, written to tmp_path, its `mjcf`
pointing at the bundled assets/mjcf/shadow_hand.xml by absolute path. The bad finger is the second one
(index), so a message naming the first finger would fail.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import ftm_jax
from hand_testlib import BUNDLED_XML

from ftm_jax.hand.model import load_hand

THUMB = {
    "joints": '["THJ5", "THJ4", "THJ3", "THJ2", "THJ1"]',
    "tip": '{ site = "th_tip" }',
    "coupling": '"C5"',
    "fmv": "[0.0, -0.7071067811865476, 0.7071067811865476]",
}
INDEX = {
    "joints": '["FFJ4", "FFJ3", "FFJ2", "FFJ1"]',
    "tip": '{ site = "ff_tip" }',
    "coupling": '"C4"',
    "fmv": "[0, 0, -1]",
}
C3 = "[[1, -1, 0, 0], [0, 1, -1, 0], [0, 0, 1, -1]]"  # 3 rows: a 3-joint finger


def spec_text(index=None, *, mjcf=None, top="", frame=None, drop=()):
  """The valid spec, with `index` keys overridden (None deletes), extra top-level lines, a [frame]."""
  fields = {**INDEX, **(index or {})}
  lines = ["schema = 1", 'name = "test_hand"', f"mjcf = {json.dumps(str(mjcf or BUNDLED_XML))}"]
  lines += [top, ""]
  if frame is not None:
    lines += ["[frame]", frame, ""]
  lines += ["[defaults]", "moment_arm = 0.01", "f_min = 0.5", "f_max = 100.0", ""]
  lines += ["[fingers.thumb]"] + [f"{k} = {v}" for k, v in THUMB.items()] + [""]
  lines += ["[fingers.index]"]
  lines += [f"{k} = {v}" for k, v in fields.items() if v is not None and k not in drop]
  return "\n".join(lines) + "\n"


def write(tmp_path, text, name="hand.toml") -> Path:
  p = tmp_path / name
  p.write_text(text, encoding="utf-8")
  return p


def check(exc_info, spec: Path, finger=None, field=None, *words):
  """The error is an FtmError naming the spec file, the finger, the field and the given words."""
  e = exc_info.value
  assert type(e) is ftm_jax.FtmError
  msg = str(e)
  assert e.source is not None and Path(e.source).resolve() == spec.resolve(), e.source
  assert e.source in msg and spec.name in msg, msg
  assert e.finger == finger, (e.finger, msg)
  if finger is not None:
    assert f"finger '{finger}'" in msg, msg
  assert e.field == field, (e.field, msg)
  if field is not None:
    assert f"field '{field}'" in msg, msg
  for w in words:
    assert w in msg, (w, msg)


def test_the_base_spec_is_valid(tmp_path):
  """Control: without a change the spec loads (so each failure below comes from its one change); so
  does a 3-joint chain FFJ3-FFJ1 with the 3-row coupling C3 used below (so the skipped-joint case
  fails for the skipped joint, not for C3)."""
  hand = load_hand(write(tmp_path, spec_text()))
  assert list(hand.fingers) == ["thumb", "index"]
  assert hand.fingers["index"].joint_names == ("FFJ4", "FFJ3", "FFJ2", "FFJ1")
  assert load_hand(write(tmp_path, spec_text({"joints": '["FFJ3", "FFJ2", "FFJ1"]',
                                              "coupling": C3}), "sub.toml"))


def test_unknown_joint(tmp_path):
  p = write(tmp_path, spec_text({"joints": '["FFJ4", "FFJ3", "FFJ2", "FFJ9"]'}))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, "index", "joints", "'FFJ9'", "unknown joint")


def test_unknown_site(tmp_path):
  p = write(tmp_path, spec_text({"tip": '{ site = "ff_nail" }'}))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, "index", "tip", "'ff_nail'", "unknown site")


def test_unknown_tip_body(tmp_path):
  p = write(tmp_path, spec_text({"tip": '{ body = "ffnail", offset = [0, 0, 0.026] }'}))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, "index", "tip", "'ffnail'", "unknown body")


def test_tip_with_both_site_and_body(tmp_path):
  p = write(tmp_path, spec_text({"tip": '{ site = "ff_tip", body = "ffdistal" }'}))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, "index", "tip")


def test_joint_of_another_finger(tmp_path):
  """A middle-finger joint in the index chain: it does not move the index tip."""
  p = write(tmp_path, spec_text({"joints": '["FFJ4", "FFJ3", "FFJ2", "MFJ1"]'}))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, "index", "joints", "'MFJ1'", "not one chain")


def test_joints_out_of_order(tmp_path):
  p = write(tmp_path, spec_text({"joints": '["FFJ4", "FFJ2", "FFJ3", "FFJ1"]'}))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, "index", "joints", "not in order")


def test_skipped_joint_in_the_middle_of_the_chain(tmp_path):
  p = write(tmp_path, spec_text({"joints": '["FFJ4", "FFJ3", "FFJ1"]', "coupling": C3}))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, "index", "joints", "'FFJ2'", "not listed")


def test_joint_listed_twice(tmp_path):
  p = write(tmp_path, spec_text({"joints": '["FFJ4", "FFJ3", "FFJ2", "FFJ2"]'}))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, "index", "joints", "twice")


@pytest.mark.parametrize("coupling, rows", [('"C5"', 5), (C3, 3)])
def test_coupling_with_the_wrong_number_of_rows(tmp_path, coupling, rows):
  p = write(tmp_path, spec_text({"coupling": coupling}))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, "index", "coupling", f"{rows} rows", "4 joints")


def test_missing_spec_file(tmp_path):
  p = tmp_path / "no_such_hand.toml"
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, None, None, "not found")


def test_missing_mjcf_file(tmp_path):
  p = write(tmp_path, spec_text(mjcf=tmp_path / "no_such_model.xml"))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, None, "mjcf", "no_such_model.xml", "not found")


def test_mjcf_that_mujoco_cannot_load(tmp_path):
  xml = tmp_path / "broken.xml"
  xml.write_text("<mujoco><worldbody><body></mujoco>", encoding="utf-8")
  p = write(tmp_path, spec_text(mjcf=xml))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, None, "mjcf", "broken.xml")


def test_malformed_toml(tmp_path):
  p = write(tmp_path, spec_text() + '[fingers.middle\njoints = ["MFJ4"\n')
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, None, None, "malformed TOML")


def test_unknown_finger_key(tmp_path):
  p = write(tmp_path, spec_text({"tendon_count": "5"}))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, "index", None, "unknown key", "'tendon_count'")


def test_unknown_key_in_defaults_is_reported_as_defaults(tmp_path):
  """A typo in [defaults] names [defaults], not the first finger the defaults were merged into."""
  p = write(tmp_path, spec_text().replace("f_min = 0.5\n", "f_min = 0.5\nf_mn = 0.5\n", 1))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, None, "defaults", "unknown key", "'f_mn'")


def test_unknown_top_level_key(tmp_path):
  p = write(tmp_path, spec_text(top='palm = "rh_palm"'))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, None, None, "unknown top-level key", "'palm'")


@pytest.mark.parametrize("key", ["fmv", "joints", "tip"])
def test_missing_required_field(tmp_path, key):
  p = write(tmp_path, spec_text(drop=(key,)))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, "index", key, "required")


@pytest.mark.parametrize("rotation, why", [
    ("[[1, 0, 0], [0, 1, 0], [0, 0, 2]]", "orthonormal"),  # not orthonormal
    ("[[1, 0, 0], [0, 1, 0], [0, 0, -1]]", "det +1"),      # a reflection
    ("[[1, 0, 0], [0, 1, 0]]", "shape"),                   # not 3 x 3
])
def test_bad_frame_rotation(tmp_path, rotation, why):
  p = write(tmp_path, spec_text(frame=f"rotation = {rotation}"))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, None, "frame.rotation", why)


def test_unknown_frame_body(tmp_path):
  p = write(tmp_path, spec_text(frame='body = "rh_palm"'))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, None, "frame.body", "'rh_palm'")


def test_finger_spec_rejects_f_min_not_below_f_max(tmp_path):
  """FingerSpec's own check (f_min < f_max) reports the spec file and the finger too."""
  p = write(tmp_path, spec_text({"f_min": "100.0", "f_max": "50.0"}))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, "index", "f_max", "f_min must be < f_max")


def test_finger_spec_rejects_direction_outside_the_fmv_half_space(tmp_path):
  p = write(tmp_path, spec_text({"directions": "[[0, 0, -1], [1, 0, 0], [0, 0.6, 0.8]]",
                                 "weights": "[2, 1, 1]"}))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, "index", "directions", "half-space", "row 2")


def test_finger_spec_rejects_q_min_not_below_q_max(tmp_path):
  p = write(tmp_path, spec_text({"q_min": "[0, 0, 0, 0]", "q_max": "[0.3, 1.5, 0, 1.5]"}))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, "index", "q_max")


# --- numbers as the user wrote them, torque-driven fingers, names -------------------------------

@pytest.mark.parametrize("key, value, field", [
    ("f_max", '"100.0"', "f_max"),
    ("f_min", "[0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, \"0.5\"]", "f_min"),
    ("fmv", '[0, 0, "-1"]', "fmv"), ("fmv", "[0, 0, true]", "fmv"),
    ("weights", '[2, 1, 1, 1, 1, 1, 1, 1, "1"]', "weights"), ("moment_arm", "true", "moment_arm"),
    ("moment_arm", "nan", "moment_arm"), ("tip", '{ body = "ffdistal", offset = [0, 0, "0.026"] }',
                                          "tip.offset"),
])
def test_a_number_written_otherwise_is_refused(tmp_path, key, value, field):
  """Strings and bools used to pass as numbers (numpy converts "0.5" and True); a NaN moment arm
  was blamed on the coupling."""
  p = write(tmp_path, spec_text({key: value}))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, "index", field)


def torque_index(**fields):
  base = {"actuation": '"torque"', "coupling": None, "torque_min": "[-0.5, -0.5, -0.5, -0.5]",
          "torque_max": "[0.5, 0.5, 0.5, 0.5]"}
  return {**base, **fields}


def test_torque_finger_control(tmp_path):
  """Control: the torque-driven index finger below loads (C = I, limits +-0.5 N m)."""
  hand = load_hand(write(tmp_path, spec_text(torque_index())))
  s = hand.fingers["index"].spec
  assert s.actuation == "torque" and list(s.f_max) == [0.5] * 4


@pytest.mark.parametrize("fields, field, words", [
    ({"torque_max": '["0.5", "0.5", "0.5", "0.5"]'}, "torque_max", ["string", "'0.5'"]),
    ({"torque_max": "[0.5, 0.5, -0.6, 0.5]"}, "torque_max", ["torque_min must be < torque_max",
                                                              "'FFJ2'"]),
    ({"torque_min": "[-0.5, 0.1, -0.5, -0.5]"}, "torque_min", ["below 0", "'FFJ3'"]),
    ({"torque_max": "[0.5, 0.5, 0.5, 0.0]"}, "torque_max", ["above 0", "'FFJ1'"]),
])
def test_torque_limits_are_reported_in_the_users_words(tmp_path, fields, field, words):
  """Bad torque limits of a torque-driven finger name torque_min / torque_max and a joint; they used
  to be reported as field 'f_min' / 'f_max' "for every tendon" (there are no tendons)."""
  p = write(tmp_path, spec_text(torque_index(**fields)))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, "index", field, *words)
  assert "tendon" not in str(e.value) and "f_m" not in str(e.value)


def test_finger_spec_errors_of_torque_fingers_are_reworded():
  """The safety net for limits that come from elsewhere (torque_from = "actuators"): FingerSpec's
  f_min / f_max wording is mapped to the torque fields."""
  from ftm_jax.hand.model import _in_torque_words
  from ftm_jax.hand.spec_file import FingerEntry
  entry = FingerEntry(name="index", joints=("a", "b", "c"), tip_site="t", tip_body=None,
                      tip_offset=np.zeros(3), coupling=np.eye(3), f_min=None, f_max=None,
                      fmv=np.array([0, 0, -1.0]), directions=np.zeros((1, 3)), weights=np.ones(1),
                      q_min=None, q_max=None, actuation="torque", torque_from=None)
  e = ftm_jax.FtmError("f_min must be < f_max for every tendon; tendon 2 has 1 >= 1", source="s",
                       finger="index", field="f_max")
  out = _in_torque_words(e, entry)
  assert out.field == "torque_max" and "for every joint; joint 2" in str(out)
  assert "tendon" not in str(out)
  out = _in_torque_words(e, dataclasses.replace(entry, torque_from="actuators"))
  assert out.field == "torque_from" and "actuators' torque limits" in str(out)


@pytest.mark.parametrize("tip", ['{ site = "ff_tip", ofset = [0, 0, 0.01] }', "{ site = 5 }"])
def test_tip_with_an_unknown_key_or_a_non_string_name(tmp_path, tip):
  """A misspelt key in the tip table used to be ignored; a number as the site name raised TypeError
  from MuJoCo's name lookup."""
  p = write(tmp_path, spec_text({"tip": tip}))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, "index", "tip")


@pytest.mark.parametrize("directions", ['{ rings = 0 }', '{ rings = "4" }', '{ rings = 4.5 }',
                                        '{ rings = 100000, azimuths = 100000 }'])
def test_bad_direction_rings(tmp_path, directions):
  """rings = 0 used to raise ValueError, "4" and 4.5 were taken as 4, and 10^10 directions ran for
  minutes building the set."""
  p = write(tmp_path, spec_text({"directions": directions}))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, "index", "directions")


def test_frame_body_that_is_not_a_name(tmp_path):
  """A list as frame.body used to raise TypeError from MuJoCo's name lookup (found by the fuzz)."""
  p = write(tmp_path, spec_text(frame='body = ["palm"]'))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, None, "frame.body")


def test_unknown_bundled_name_lists_the_bundled_hands(tmp_path):
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand("leap")
  msg = str(e.value)
  assert "not a bundled hand" in msg and "['shadow']" in msg and "not a file" in msg
  with pytest.raises(ftm_jax.FtmError, match="is a directory"):
    load_hand(tmp_path)
  p = write(tmp_path, spec_text(mjcf=tmp_path))
  with pytest.raises(ftm_jax.FtmError) as e:
    load_hand(p)
  check(e, p, None, "mjcf", "is a directory")
