"""``ftm-jax map`` with several processes: ``--processes N`` on this machine and the cluster options
(:mod:`ftm_jax.cli.launch`). Run as real commands (subprocesses): what a user types.

* ``--processes 2`` writes, from process 0 only, the map the one-process build gives for the same
  seed (the fields copied from each voxel's winner bitwise; R, DMI, FtM to 1e-6 of their largest
  value, as tests/test_distributed.py explains).
* Faults: a worker killed mid-build stops the run within seconds (the supervisor stops the
  others: no hang, one ``error:`` line naming the process, nothing written); with the cluster
  options, where each process has its own supervisor, the surviving process is ended by JAX's
  runtime within the timeout (its heartbeat) and says so in one line; a process whose peers never
  join gives up after the timeout.
* Bad options are refused before any process starts, naming the option.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from conftest import SMALL_MAP
from ftm_jax.cli import launch
from ftm_jax.maps import build_map, load_map

SMALL = ["--voxel-size", "0.004", "--candidates", str(SMALL_MAP["candidates"]), "--chunk-size",
         str(SMALL_MAP["chunk_size"]), "--no-plot", "--quiet"]


def _env(**extra) -> dict:
  env = {k: v for k, v in os.environ.items() if not k.startswith("FTM_JAX_")}
  env.update(JAX_PLATFORMS="cpu", FTM_JAX_COMPILE_CACHE="off", **extra)
  return env


def _cli(*args, **extra):
  return subprocess.Popen([sys.executable, "-m", "ftm_jax.cli", *args], env=_env(**extra),
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_header(proc, timeout: float = 120.0) -> str:
  """Read the command's stdout until its header line (printed once every process has joined and
  the hand is loaded: the build starts next)."""
  deadline = time.monotonic() + timeout
  line = ""
  while time.monotonic() < deadline:
    line = proc.stdout.readline()
    if "ftm-jax map:" in line:
      return line
    assert line or proc.poll() is None, proc.stderr.read()[-3000:]
  raise AssertionError("no header line")


def _children(pid: int) -> list[int]:
  kids = []
  for t in Path(f"/proc/{pid}/task").iterdir():
    kids += [int(x) for x in (t / "children").read_text().split()]
  return kids


def test_two_processes_write_the_one_process_map(shadow, tmp_path):
  out = tmp_path / "maps"
  p = _cli("map", "--finger", "index", *SMALL, "--out", str(out), "--processes", "2")
  stdout, stderr = p.communicate(timeout=600)
  assert p.returncode == 0, stdout[-2000:] + stderr[-3000:]
  assert "2 cpu devices in 2 processes" in stdout
  assert "[Gloo]" not in stdout + stderr and "Check failure" not in stderr
  assert sorted(x.name for x in out.iterdir()) == ["index.npz", "summary.json"]
  got = load_map(out / "index.npz")
  ref = build_map(shadow, "index", key=jax.random.key(0), **SMALL_MAP)
  for f in ("reachable", "counts", "q", "jli", "fi", "peak_forces"):
    assert np.array_equal(getattr(ref, f), getattr(got, f)), f
  for f in ("radius", "dmi", "ftm"):
    x, y = getattr(ref, f), getattr(got, f)
    assert np.abs(x - y).max() <= 1e-6 * np.abs(x).max(), f
  assert '"processes": 2' in (out / "summary.json").read_text()


def test_a_killed_process_stops_the_run_without_output(tmp_path):
  out = tmp_path / "maps"
  p = _cli("map", *SMALL, "--out", str(out), "--processes", "2")
  _wait_for_header(p)
  workers = _children(p.pid)
  assert len(workers) == 2
  os.kill(workers[1], signal.SIGKILL)
  t0 = time.monotonic()
  _, stderr = p.communicate(timeout=60)
  took = time.monotonic() - t0
  assert p.returncode == 1
  assert took < launch.GRACE_SECONDS + 5, took
  assert "error: process 1 of 2 was killed by signal SIGKILL; stopped the other 1; nothing " \
         "written to" in stderr
  assert "Check failure" not in stderr and "Traceback" not in stderr
  assert not out.exists() or list(out.iterdir()) == []
  for w in workers:  # no worker left behind
    assert not Path(f"/proc/{w}").exists() or \
        "zombie" in Path(f"/proc/{w}/status").read_text()


def test_cluster_process_ends_within_the_timeout_when_another_dies(tmp_path):
  out, port, timeout = tmp_path / "maps", launch.free_port(), 5
  cluster = ["--coordinator", f"127.0.0.1:{port}", "--num-processes", "2", "--timeout",
             str(timeout)]
  procs = [_cli("map", "--finger", "index", *SMALL, "--out", str(out), *cluster, "--process-id",
                str(i)) for i in range(2)]
  for p in procs:
    _wait_for_header(p)
  (worker,) = _children(procs[1].pid)
  os.kill(worker, signal.SIGKILL)
  t0 = time.monotonic()
  _, stderr = procs[0].communicate(timeout=120)
  took = time.monotonic() - t0
  procs[1].communicate(timeout=60)
  assert procs[0].returncode == 1 and procs[1].returncode == 1
  # JAX's heartbeat timeout, then its shutdown barrier (seen: 7-12 s for a 5 s timeout)
  assert took < 3 * timeout + 10, took
  assert stderr.strip().splitlines()[-1].startswith(
      "error: process 0 of 2 was killed by signal SIGABRT: JAX's distributed runtime ended it: "
      "another process died, or did not join or answer within the 5 s timeout")
  assert "Check failure" not in stderr and "    @ " not in stderr
  assert not out.exists() or list(out.iterdir()) == []


def test_a_process_whose_peers_never_join_gives_up(tmp_path):
  t0 = time.monotonic()
  p = _cli("map", "--finger", "index", *SMALL, "--out", str(tmp_path / "m"), "--coordinator",
           f"127.0.0.1:{launch.free_port()}", "--num-processes", "2", "--process-id", "0",
           FTM_JAX_TIMEOUT="3")
  _, stderr = p.communicate(timeout=120)
  assert p.returncode == 1 and time.monotonic() - t0 < 60
  assert "error: process 0 of 2" in stderr and "within the 3 s timeout" in stderr
  assert "DEADLINE_EXCEEDED" in stderr


@pytest.mark.parametrize("args,env,text", [
    (["--processes", "0"], {}, "argument --processes: expected a positive whole number"),
    (["--process-id", "1"], {}, "need --coordinator"),
    (["--coordinator", "nohost"], {}, "expected HOST:PORT"),
    (["--coordinator", "h:1", "--num-processes", "2"], {}, "FTM_JAX_PROCESS_ID"),
    (["--processes", "2"], {"FTM_JAX_COORDINATOR": "h:1", "FTM_JAX_NUM_PROCESSES": "2",
                            "FTM_JAX_PROCESS_ID": "0"}, "option --processes"),
    ([], {"FTM_JAX_COORDINATOR": "h:1", "FTM_JAX_NUM_PROCESSES": "x", "FTM_JAX_PROCESS_ID": "0"},
     "environment, field 'FTM_JAX_NUM_PROCESSES': expected an integer"),
    (["--timeout", "0"], {}, "argument --timeout"),
])
def test_bad_options_are_refused_before_any_process_starts(tmp_path, args, env, text):
  p = _cli("map", "--out", str(tmp_path / "m"), *args, **env)
  stdout, stderr = p.communicate(timeout=120)
  assert p.returncode == 2, stdout + stderr
  assert stderr.startswith("error:") and text in stderr, stderr
  assert "Traceback" not in stderr and not (tmp_path / "m").exists()


def test_existing_outputs_are_refused_before_any_process_starts(tmp_path):
  out = tmp_path / "m"
  out.mkdir()
  (out / "summary.json").write_text("mine")
  p = _cli("map", "--out", str(out), "--processes", "2")
  _, stderr = p.communicate(timeout=120)
  assert p.returncode == 2 and "would overwrite" in stderr and "--force" in stderr
  assert (out / "summary.json").read_text() == "mine"
