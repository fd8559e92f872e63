"""Several processes, one map: strong and weak scaling of a whole-hand map over local processes.

Cases (each a fresh set of processes; whole bundled Shadow Hand at 2 mm, the CPU chunk size):

* ``1 process, 1 core`` (the baseline of every row): ``build_map`` in one process pinned to one
  core, ``n`` candidates per finger;
* ``2 processes, 1 core each (strong)``: the same ``n`` over two processes (coordinator on
  127.0.0.1, Gloo collectives), each pinned to its own core: the same map, the time should halve;
* ``2 processes, 1 core each (weak)``: ``2 n`` over two processes: twice the work, the time should
  stay;
* ``1 process, 2 cores``: the plain one-process run with XLA's threads on both cores, for reference
  (what ``--processes`` competes with on one machine).

Time is the compiled map program's ``run_seconds`` on process 0 (the processes meet in the final
merge, so it covers every process's share), median over the repeats after a first, compiling call.
Peak memory is the largest host RSS high-water mark among a case's processes (the sum is recorded
too). The case's processes are started by this benchmark's case process, as ``ftm-jax map
--processes`` does.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from benchmarks import common

NAME = "processes"
MODULE = "benchmarks.bench_processes"

FULL = dict(candidates=1 << 17, voxel_size=0.002, chunk=1 << 14, repeats=2)
QUICK = dict(candidates=1 << 12, voxel_size=0.004, chunk=1 << 11, repeats=1)

WORKER = """
import json, os, sys, time
sys.path.insert(0, {root!r})
from ftm_jax import distributed
c = distributed.cluster()
if c is not None:
  distributed.initialize(c)
import jax
import numpy as np
from benchmarks import common
from ftm_jax.hand.model import load_hand
from ftm_jax.maps import build_map
case = json.loads(os.environ["FTM_BENCH_CASE"])
hand = load_hand("shadow")
devices = jax.devices() if jax.process_count() > 1 else None
kw = dict(voxel_size=case["voxel_size"], candidates=case["n"], chunk_size=case["chunk"],
          key=jax.random.key(case["seed"]), devices=devices)
t0 = time.perf_counter()
first = build_map(hand, None, **kw)
first_s = time.perf_counter() - t0
runs = []
for _ in range(case["repeats"]):
  maps = build_map(hand, None, **kw)
  runs.append(next(iter(maps.values())).metadata["run_seconds"])
out = {{"process": jax.process_index(), "processes": jax.process_count(),
       "devices": len(jax.devices()), "runs": runs, "first_call_s": first_s,
       "compile_s": next(iter(first.values())).metadata["compile_seconds"],
       "affinity": sorted(os.sched_getaffinity(0)),
       "reachable_voxels": {{n: int(m.num_reachable) for n, m in maps.items()}},
       "ftm_sum": {{n: float(np.sum(m.ftm, dtype=np.float64)) for n, m in maps.items()}},
       "memory": common.memory_snapshot()}}
with open(os.environ["FTM_BENCH_OUT"] + f".{{jax.process_index()}}", "w") as f:
  json.dump(out, f)
"""


def _free_port() -> int:
  import socket
  with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    return s.getsockname()[1]


def run_case(case: dict) -> dict:
  """Start the case's processes, wait for them, gather what each measured."""
  procs_n, cores = case["processes"], sorted(os.sched_getaffinity(0))
  per = case["cores_per_process"]
  if procs_n * per > len(cores):
    raise RuntimeError(f"{procs_n} processes x {per} cores need more than the {len(cores)} here")
  address = f"127.0.0.1:{_free_port()}"
  with tempfile.TemporaryDirectory() as tmp:
    out = os.path.join(tmp, "r")
    procs = []
    for i in range(procs_n):
      env = {k: v for k, v in os.environ.items() if not k.startswith("FTM_JAX_")}
      env.update(FTM_BENCH_CASE=json.dumps(case), FTM_BENCH_OUT=out, JAX_PLATFORMS="cpu",
                 FTM_JAX_COMPILE_CACHE="off")
      if procs_n > 1:
        env.update(FTM_JAX_COORDINATOR=address, FTM_JAX_NUM_PROCESSES=str(procs_n),
                   FTM_JAX_PROCESS_ID=str(i), FTM_JAX_TIMEOUT="600")
      mine = set(cores[i * per:(i + 1) * per])
      procs.append(subprocess.Popen(
          [sys.executable, "-c", WORKER.format(root=str(common.ROOT))], env=env,
          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
          preexec_fn=lambda m=mine: os.sched_setaffinity(0, m)))
    results = []
    for i, p in enumerate(procs):
      _, err = p.communicate()
      if p.returncode != 0:
        raise RuntimeError(f"process {i} exited with {p.returncode}: {err[-2000:]}")
      with open(f"{out}.{i}") as f:
        results.append(json.load(f))
  lead = results[0]
  runs = lead["runs"]
  med = float(np.median(runs))
  items = case["n"] * len(lead["reachable_voxels"])
  peaks = [r["memory"].get("host_peak_rss_bytes") or 0 for r in results]
  return {"items": items, "repeats": len(runs),
          "time_s": {"min": min(runs), "median": med, "max": max(runs), "all": runs},
          "first_call_s": lead["first_call_s"], "compile_s": lead["compile_s"],
          "compile_s_per_process": [r["compile_s"] for r in results],
          "throughput_items_per_s": items / med, "throughput_best_items_per_s": items / min(runs),
          "time_per_item_s": med / items, "processes": lead["processes"],
          "devices": lead["devices"], "affinity": [r["affinity"] for r in results],
          "reachable_voxels": lead["reachable_voxels"], "ftm_sum": lead["ftm_sum"],
          "peak_memory_per_process_bytes": peaks, "peak_memory_sum_bytes": sum(peaks),
          "_memory": {"host_peak_rss_bytes": max(peaks),
                      "host_peak_rss_source": "max over the case's processes (VmHWM)"}}


def add_arguments(p) -> None:
  p.add_argument("--candidates", type=int, default=None, help="candidates per finger, 1 process")
  p.add_argument("--voxel-size", dest="voxel_size", type=float, default=None)
  p.add_argument("--chunk", type=int, default=None)


def _label(c: dict) -> str:
  if c["processes"] == 1:
    return f"1 process, {c['cores_per_process']} core{'s' if c['cores_per_process'] > 1 else ''}"
  return f"{c['processes']} processes, 1 core each ({c['scaling']})"


def main(args) -> list:
  p = common.plan(args, FULL, QUICK, ("candidates", "voxel_size", "chunk", "repeats"))
  started, load0 = common.utc_now(), common.load_average()
  print(f"[processes] plan: {p}", flush=True)
  n = p["candidates"]
  base = dict(kind="map", voxel_size=p["voxel_size"], chunk=p["chunk"], repeats=p["repeats"],
              seed=args.seed)
  cases = [dict(base, n=n, processes=1, cores_per_process=1, scaling="baseline"),
           dict(base, n=n, processes=2, cores_per_process=1, scaling="strong"),
           dict(base, n=2 * n, processes=2, cores_per_process=1, scaling="weak"),
           dict(base, n=n, processes=1, cores_per_process=2, scaling="threads")]
  for c in cases:
    c["label"] = _label(c)
  results = common.run_cases(MODULE, cases, x64=False, isolate=True, timeout_s=3000)
  entries = []
  for r in results:
    c = r["case"]
    e = {"name": c["label"], "label": c["label"], "n": c["n"], "processes": c["processes"],
         "cores_per_process": c["cores_per_process"], "scaling": c["scaling"],
         "voxel_size": c["voxel_size"], "chunk": c["chunk"]}
    if "error" in r:
      e["error"] = r["error"]
    else:
      common.copy_fields(e, r, common.TIMING_FIELDS + (
          "compile_s_per_process", "processes", "devices", "affinity", "reachable_voxels",
          "ftm_sum", "peak_memory_per_process_bytes", "peak_memory_sum_bytes")
          + common.WORKER_FIELDS)
      e.update(common.peak_memory_fields(r, "largest host peak RSS among the case's processes"))
      e["items_unit"] = "finger candidates (configuration -> kinematics, metrics, voxel selection)"
    entries.append(e)
  by = {e["scaling"]: e for e in entries}
  b = by["baseline"]
  comparisons, headline = [], {}
  ok = lambda e: "time_s" in e
  for k in ("strong", "weak", "threads"):
    if ok(by[k]) and ok(b):
      comparisons.append(common.compare(by[k], b))
  if all(ok(by[k]) for k in by):
    t1, ts, tw = (by[k]["time_s"]["median"] for k in ("baseline", "strong", "weak"))
    headline = {"strong_speedup_2_processes": t1 / ts, "strong_efficiency": t1 / ts / 2,
                "weak_efficiency": t1 / tw,
                "threads_speedup_2_cores": t1 / by["threads"]["time_s"]["median"],
                "strong_map_equals_baseline": by["strong"]["reachable_voxels"]
                == b["reachable_voxels"] and all(
                    abs(by["strong"]["ftm_sum"][f] - b["ftm_sum"][f])
                    <= 1e-5 * max(abs(b["ftm_sum"][f]), 1.0) for f in b["ftm_sum"]),
                "compile_s_1_process": b["compile_s"],
                "compile_s_2_processes": max(by["strong"]["compile_s_per_process"])}
  payload = common.header(NAME, args, results, started, load0)
  payload.update({
      "sizes": p,
      "workload": {"items": "one finger candidate of the whole bundled Shadow Hand map",
                   "note": "strong: same candidates over 2 processes; weak: twice the "
                           "candidates over 2 processes; each process pinned to its core(s)"},
      "baselines_dtype": "f32",
      "cases": entries,
      "comparisons": comparisons,
      "comparison_note": "ratio = throughput (finger candidates/s) over the 1-process, 1-core "
                         "run's, measured in this run; strong ideal 2x, weak ideal 2x "
                         "(twice the work in the same time)",
      "headline": headline,
  })
  return [common.write_and_report(NAME, "cpu", "f32", payload, "finger-candidates/s", 28)]
