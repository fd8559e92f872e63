"""``ftm-jax grasp`` on saved small maps: output, files, exit codes, and errors as FtmError lines.

The command verifies its answer: status 0 only for a grasp that passed, 1 with one ``error:`` line
when the best grasp failed verification (``--report-anyway``: reported, marked failed, status 0),
2 for bad input. The search budget is ``grasp_setup.SMALL`` (the ``verified`` fixture's program).
"""

import json

import pytest

from ftm_jax import cli

from grasp_setup import SMALL

BUDGET = ["--starts", str(SMALL["starts"]), "--steps", str(SMALL["steps"])]


@pytest.fixture(scope="module")
def maps_dir(tmp_path_factory, small_maps):
  from ftm_jax.maps import save_maps
  d = tmp_path_factory.mktemp("grasp_cli") / "maps"
  save_maps({n: small_maps[n] for n in ("thumb", "index", "middle")}, d)
  return d


def test_grasp_command_exit_status_follows_verification(tmp_path, maps_dir, capsys, verified):
  """The command's answer is the verified search's (same key, budget): exit 0 and a drawn grasp
  when it passed; exit 1, one error line saying why and no picture when it failed."""
  out = tmp_path / "out"
  rc = cli.main(["grasp", "--object", "sphere", "--radius", "0.025", "--fingers",
                 "thumb,index,middle", "--maps", str(maps_dir), "--out", str(out)] + BUDGET)
  cap = capsys.readouterr()
  doc = json.loads((out / "grasp.json").read_text())
  assert doc["feasible"] == verified.feasible == doc["verified"]
  if verified.feasible:
    assert rc == 0 and cap.err == ""
    for word in ("pose: x_o", "assignment:", "objective (eq. 32", "FtM map", "FtM dir",
                 "verification: ok"):
      assert word in cap.out
    assert doc["objective"] == verified.objective and doc["assignment"] == verified.assignment
    assert (out / "grasp.png").stat().st_size > 10_000
  else:
    lines = cap.err.strip().splitlines()
    assert rc == 1 and len(lines) == 1
    assert lines[0].startswith("error: the best grasp failed verification: ")
    assert verified.verification.status in lines[0]
    assert "verification: FAILED" in cap.out
    assert doc["verification"]["ok"] is False
    assert doc["verification"]["status"] == verified.verification.status
    assert not (out / "grasp.png").exists()
  # nothing is overwritten without --force
  rc = cli.main(["grasp", "--maps", str(maps_dir), "--out", str(out)] + BUDGET)
  assert rc == 2 and "would overwrite" in capsys.readouterr().err


@pytest.fixture
def failing(monkeypatch):
  """Every verification fails: the real checks run, then one more reason is added (the CLI's
  handling of a failed grasp, whatever the small maps' search finds; the library's own verdicts are
  tested in test_verified_search.py)."""
  from ftm_jax.grasp import verify
  real = verify.verify_grasp

  def verify_grasp(*args, **kwargs):
    v = real(*args, **kwargs)
    status = "forced by the test" if v.ok else v.status + "; forced by the test"
    return v._replace(ok=False, status=status, checks=dict(v.checks, forced=False))

  monkeypatch.setattr(verify, "verify_grasp", verify_grasp)


def test_failed_verification_exits_1_with_one_line(tmp_path, maps_dir, capsys, failing):
  out = tmp_path / "out"
  rc = cli.main(["grasp", "--maps", str(maps_dir), "--out", str(out)] + BUDGET)
  cap = capsys.readouterr()
  lines = cap.err.strip().splitlines()
  assert rc == 1 and len(lines) == 1, cap.err
  assert lines[0].startswith("error: the best grasp failed verification: ")
  assert "forced by the test" in lines[0]
  assert "verification: FAILED" in cap.out and "pose: x_o" not in cap.out
  doc = json.loads((out / "grasp.json").read_text())
  assert doc["feasible"] is False and doc["verified"] is False
  assert "forced by the test" in doc["verification"]["status"]
  assert "no answer passed verification" in doc["search"]["message"]
  assert not (out / "grasp.png").exists()


def test_report_anyway_reports_a_failed_grasp_as_failed(tmp_path, maps_dir, capsys, failing):
  """With --report-anyway the failed best grasp is printed and drawn, marked failed (a warning
  line, "feasible": false in grasp.json), and the command exits 0."""
  out = tmp_path / "out"
  rc = cli.main(["grasp", "--maps", str(maps_dir), "--out", str(out), "--report-anyway"]
                + BUDGET)
  cap = capsys.readouterr()
  assert rc == 0
  assert cap.err.startswith("warning: reporting a grasp that failed verification")
  assert cap.err.count("\n") == 1
  assert "pose: x_o" in cap.out and "verification: FAILED" in cap.out
  doc = json.loads((out / "grasp.json").read_text())
  assert doc["feasible"] is False and doc["verified"] is False
  assert doc["objective"] > 0 and sorted(doc["assignment"]) == ["index", "middle", "thumb"]
  assert (out / "grasp.png").stat().st_size > 10_000


def test_grasp_command_errors(tmp_path, capsys):
  rc = cli.main(["grasp", "--maps", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o")])
  assert rc == 2 and "error:" in capsys.readouterr().err
  rc = cli.main(["grasp", "--fingers", "thumb,pinky", "--out", str(tmp_path / "o")])
  err = capsys.readouterr().err
  assert rc == 2 and "pinky" in err
  rc = cli.main(["grasp", "--object", "box", "--radius", "0.02", "--out", str(tmp_path / "o")])
  err = capsys.readouterr().err
  assert rc == 2 and err.count("\n") == 1 and "a box has no radius" in err
  rc = cli.main(["grasp", "--quality", "eq32", "--out", str(tmp_path / "o")])
  err = capsys.readouterr().err
  assert rc == 2 and err.count("\n") == 1 and "--quality" in err
