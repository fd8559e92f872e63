"""``ftm-jax grasp`` on saved small maps: output, files, and errors as FtmError lines."""

import json

from ftm_jax import cli


def test_grasp_command_on_saved_maps(tmp_path, small_maps, capsys, grasp):
  from ftm_jax.maps import save_maps
  maps_dir = tmp_path / "maps"
  save_maps({n: small_maps[n] for n in ("thumb", "index", "middle")}, maps_dir)
  out = tmp_path / "out"
  rc = cli.main(["grasp", "--object", "sphere", "--radius", "0.025", "--fingers",
                 "thumb,index,middle", "--maps", str(maps_dir), "--out", str(out)])
  text = capsys.readouterr().out
  assert rc == 0
  for word in ("pose: x_o", "assignment:", "objective (eq. 32", "FtM map", "FtM dir"):
    assert word in text
  doc = json.loads((out / "grasp.json").read_text())
  assert doc["feasible"] and doc["objective"] == grasp.objective
  assert doc["assignment"] == grasp.assignment
  assert (out / "grasp.png").stat().st_size > 10_000
  # nothing is overwritten without --force
  rc = cli.main(["grasp", "--maps", str(maps_dir), "--out", str(out)])
  assert rc == 2 and "would overwrite" in capsys.readouterr().err


def test_grasp_command_errors(tmp_path, capsys):
  rc = cli.main(["grasp", "--maps", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o")])
  assert rc == 2 and "error:" in capsys.readouterr().err
  rc = cli.main(["grasp", "--fingers", "thumb,pinky", "--out", str(tmp_path / "o")])
  err = capsys.readouterr().err
  assert rc == 2 and "pinky" in err
