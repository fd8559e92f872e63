"""The grasp checks refuse, by name, fingers whose force polytope they do not build (coupled joints,
C(q) from MJCF tendons, shared actuators), in the library and in the CLI before any work."""

import pathlib

import pytest

from ftm_jax.cli import main
from ftm_jax.errors import FtmError
from ftm_jax.grasp.hold import check_fingers
from ftm_jax.hand.model import load_hand

ROOT = pathlib.Path(__file__).resolve().parents[2]
AERO = ROOT / "assets" / "examples" / "tetheria_aero_hand.toml"
SHARED = ROOT / "assets" / "examples" / "shared_actuator_index.toml"


def test_the_bundled_hand_is_supported(shadow):
  check_fingers(shadow, ("thumb", "index", "middle"))


def test_a_shared_actuator_finger_is_refused():
  hand = load_hand(SHARED)
  with pytest.raises(FtmError, match="share actuators") as e:
    check_fingers(hand, ("index",))
  assert e.value.finger == "index"


@pytest.mark.skipif(not (ROOT.parent / "shared" / "fixtures").is_dir(),
                    reason="needs ../shared (the Tetheria Aero Hand)")
def test_mjcf_coupled_fingers_are_refused_and_the_cli_says_so_in_one_line(capsys, tmp_path):
  hand = load_hand(AERO)
  with pytest.raises(FtmError, match="coupled by the MJCF's equalities") as e:
    check_fingers(hand, ("thumb", "index"))
  assert e.value.finger == "thumb"
  assert main(["grasp", "--hand", str(AERO), "--fingers", "thumb,index,middle",
               "--out", str(tmp_path / "g")]) == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert err[-1].startswith("error: ") and "thumb" in err[-1] and "Traceback" not in "".join(err)
  assert not (tmp_path / "g").exists()
