"""Maps and design sweeps made by several processes (JAX's multi-process runtime, Gloo collectives
between local CPU processes, coordinator on 127.0.0.1) equal the one-process results for the same
key: which candidate wins each voxel, and every field copied from it, bitwise; the fields XLA may
round differently in a separately compiled (sharded) program, R(P_acc), DMI, FtM, the sweep's
scores, to 1e-6 of the field's largest value (seen: ~2e-7 in float32).

Each run is ``tests/distributed_worker.py`` (a single finger's map, a map of two fingers in one
program, a sweep of 5 designs over 1, 2 or 4 processes). The one-process reference runs with four
local devices, so it also checks ``build_map(devices=...)`` over the devices of one process. The
2-process run covers all three; the 4-process run the finger's map and the sweep (the same candidate
count split four ways, unevenly: 3 * 4096 + 123), not the two fingers' map, whose program compiled
in each of 4 processes on a 2-core machine costs more than the rest of the run.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ftm_jax import distributed
from ftm_jax.cli import launch
from ftm_jax.errors import FtmError

from distributed_worker import HAND

WORKER = Path(__file__).with_name("distributed_worker.py")
#: The workers compile several programs for tiny inputs: XLA's optimisation passes cost more here
#: than they save (the reference and the multi-process runs use the same flag).
XLA_FLAGS = "--xla_backend_optimization_level=0"
#: Fields compared to 1e-6 of their largest value; the rest bitwise.
ROUNDED = ("radius", "dmi", "ftm", "r_max", "scores")


def _env(**extra) -> dict:
  env = {k: v for k, v in os.environ.items() if not k.startswith("FTM_JAX_")}
  env.update(JAX_PLATFORMS="cpu", FTM_JAX_COMPILE_CACHE="off", **extra)
  return env


def _run(out: Path, processes: int, *args: str, **extra) -> np.lib.npyio.NpzFile:
  """Run the worker (with ``args``) as ``processes`` processes (each pinned to one of this
  machine's cores, in turn) and return process 0's results."""
  if processes == 1:
    res = subprocess.run([sys.executable, str(WORKER), str(out), *args], capture_output=True,
                         text=True,
                         env=_env(XLA_FLAGS=XLA_FLAGS + " --xla_force_host_platform_device_count=4",
                                  **extra), timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-4000:]
    return np.load(out)
  address = f"127.0.0.1:{launch.free_port()}"
  cores = sorted(os.sched_getaffinity(0))
  procs = []
  for i in range(processes):
    env = _env(XLA_FLAGS=XLA_FLAGS, FTM_JAX_COORDINATOR=address,
               FTM_JAX_NUM_PROCESSES=str(processes), FTM_JAX_PROCESS_ID=str(i),
               FTM_JAX_TIMEOUT="120", **extra)
    core = {cores[i % len(cores)]}
    procs.append(subprocess.Popen([sys.executable, str(WORKER), str(out), *args], env=env,
                                  text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  preexec_fn=lambda c=core: os.sched_setaffinity(0, c)))
  outs = [p.communicate(timeout=600) for p in procs]
  for i, (p, (o, e)) in enumerate(zip(procs, outs)):
    assert p.returncode == 0 and f"process {i} of {processes}: OK" in o, o[-2000:] + e[-4000:]
  return np.load(out)


def _differences(a, pa: str, b, pb: str) -> list[str]:
  """Keys under prefix ``pa`` of ``a`` whose values differ from those under ``pb`` of ``b``."""
  keys = [k for k in a.files if k.startswith(pa + ".")]
  assert keys, pa
  bad = []
  for k in keys:
    x, y = np.asarray(a[k]), np.asarray(b[pb + k[len(pa):]])
    if x.shape != y.shape:
      bad.append(f"{k}: shape {x.shape} vs {y.shape}")
    elif k.endswith(ROUNDED):
      scale = float(np.abs(x).max(initial=0.0))
      err = float(np.abs(x.astype(np.float64) - y).max(initial=0.0))
      if err > 1e-6 * scale:
        bad.append(f"{k}: {err / scale:.1e} of the largest value")
    elif not np.array_equal(x, y):
      bad.append(f"{k}: not identical")
  return bad


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
  return _run(tmp_path_factory.mktemp("one") / "r.npz", 1)


def test_reference_is_not_trivial_and_local_devices_agree(reference):
  assert int(reference["processes"]) == 1 and int(reference["devices"]) == 4
  for n in HAND:
    assert int(reference[f"hand.{n}.reachable"].sum()) > 500, n
  assert not any(k.startswith("hand.") and k.split(".")[1] not in HAND for k in reference.files)
  assert int(reference["finger.index.reachable"].sum()) > 500
  s = reference["sweep.scores"]
  assert np.all(np.isfinite(s)) and len(np.unique(s)) == 5  # five designs, five different scores
  assert _differences(reference, "hand", reference, "devices") == []


@pytest.mark.parametrize("processes,parts", [(2, ("finger", "hand", "sweep")),
                                             (4, ("finger", "sweep"))])
def test_processes_give_the_one_process_results(reference, tmp_path, processes, parts):
  res = _run(tmp_path / "r.npz", processes, *(() if "hand" in parts else ("--no-hand",)))
  assert int(res["processes"]) == processes and int(res["devices"]) == processes
  assert ("hand" in parts) == any(k.startswith("hand.") for k in res.files)
  bad = [d for p in parts for d in _differences(reference, p, res, p)]
  assert bad == []


def test_cluster_from_arguments_and_environment():
  assert distributed.cluster(environ={}) is None
  env = {"FTM_JAX_COORDINATOR": "10.0.0.1:1234", "FTM_JAX_NUM_PROCESSES": "3",
         "FTM_JAX_PROCESS_ID": "2"}
  assert distributed.cluster(environ=env) == distributed.Cluster("10.0.0.1:1234", 3, 2, 60)
  # arguments win over the environment
  assert distributed.cluster("h:5", 2, 0, 7, environ=env) == distributed.Cluster("h:5", 2, 0, 7)
  assert distributed.cluster("auto", environ={}) == distributed.Cluster("auto", None, None, 60)


@pytest.mark.parametrize("env,field,text", [
    ({"FTM_JAX_COORDINATOR": "nohost"}, "FTM_JAX_COORDINATOR", "HOST:PORT"),
    ({"FTM_JAX_COORDINATOR": "h:99999"}, "FTM_JAX_COORDINATOR", "HOST:PORT"),
    ({"FTM_JAX_COORDINATOR": "h:1"}, "FTM_JAX_NUM_PROCESSES", "must be given too"),
    ({"FTM_JAX_COORDINATOR": "h:1", "FTM_JAX_NUM_PROCESSES": "2"}, "FTM_JAX_PROCESS_ID",
     "must be given too"),
    ({"FTM_JAX_COORDINATOR": "h:1", "FTM_JAX_NUM_PROCESSES": "two", "FTM_JAX_PROCESS_ID": "0"},
     "FTM_JAX_NUM_PROCESSES", "integer"),
    ({"FTM_JAX_COORDINATOR": "h:1", "FTM_JAX_NUM_PROCESSES": "2", "FTM_JAX_PROCESS_ID": "2"},
     "FTM_JAX_PROCESS_ID", "0 .. 1"),
    ({"FTM_JAX_COORDINATOR": "h:1", "FTM_JAX_NUM_PROCESSES": "0", "FTM_JAX_PROCESS_ID": "0"},
     "FTM_JAX_NUM_PROCESSES", ">= 1"),
    ({"FTM_JAX_COORDINATOR": "h:1", "FTM_JAX_NUM_PROCESSES": "2", "FTM_JAX_PROCESS_ID": "0",
      "FTM_JAX_TIMEOUT": "0"}, "FTM_JAX_TIMEOUT", ">= 1"),
])
def test_bad_cluster_settings_name_the_variable(env, field, text):
  with pytest.raises(FtmError, match=text) as e:
    distributed.cluster(environ=env)
  assert e.value.field == field and e.value.source == "environment"
