"""Design sweep benchmark: maps per second for K = 1, 8, 64 designs of one finger in one compiled call.

The bundled Shadow Hand's index finger; K designs whose moment arms and force limits are the
hand's scaled by factors drawn uniformly from [0.7, 1.3] (``--seed``). Every design's map has the
same candidates (``--candidates`` quasi-random configurations, key 0), grid (``build_map``'s for
the hand, 2 mm) and R_max (the hand's own map's), and is scored by the mean FtM over its reachable
voxels (``objective="workspace"``).

Cases (each in a fresh subprocess, which also gives its peak memory):

* ``ftm_jax/sweep K=<K>``: :func:`ftm_jax.design.sweep.sweep_designs`, the K maps in one compiled
  call, ``--batch`` designs at a time (a vmap over the design parameters inside ``lax.map``). Time:
  the compiled call's wall time (``SweepResult.seconds``), median over ``--repeats`` calls (each
  call compiles again; the compile time is reported apart).
* ``build_map loop`` (the baseline): what a user does without the sweep, one
  ``build_map(design_hand(hand, finger, d), ...)`` and ``score_map`` per design, for the first
  ``--loop-designs`` designs (the map program compiled once, before the timing: every design
  reuses it). Its scores are compared with the sweep's for the same designs (they must agree to
  1e-5 relative: the sweep's definition).

Throughput unit: maps per second (one design's whole map: candidates -> kinematics, metrics, voxel
selection, score).
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks import common

NAME = "sweep"
MODULE = "benchmarks.bench_sweep"
FINGER = "index"

FULL = dict(sizes=[1, 8, 64], voxel_size=0.002, candidates=1 << 14, batch=8, loop_designs=8,
            repeats=2)
QUICK = dict(sizes=[1, 4], voxel_size=0.004, candidates=1 << 11, batch=2, loop_designs=2, repeats=1)


def designs(hand, k: int, seed: int) -> list:
  """K designs of the index finger: the hand's moment arms and force limits scaled by factors
  uniform in [0.7, 1.3] (deterministic in ``seed``)."""
  from ftm_jax.design import objective as O
  d0 = O.initial_design(hand, FINGER)
  rng = np.random.default_rng(seed)
  return [d0._replace(moment_arms=d0.moment_arms * rng.uniform(0.7, 1.3, d0.moment_arms.shape),
                      f_max=d0.f_max * rng.uniform(0.7, 1.3, d0.f_max.shape)) for _ in range(k)]


def _setup(case: dict):
  import jax
  from ftm_jax.hand.model import load_hand
  from ftm_jax.maps import build_map
  hand = load_hand("shadow")
  key = jax.random.key(0)
  base = build_map(hand, FINGER, voxel_size=case["voxel_size"], candidates=case["candidates"],
                   chunk_size=case["candidates"], key=key)
  return hand, key, base


def _sweep_case(case: dict) -> dict:
  from ftm_jax.design import objective as O
  from ftm_jax.design.sweep import stack_designs, sweep_designs
  hand, key, base = _setup(case)
  ds = designs(hand, case["n"], case["seed"])
  stacked = stack_designs(ds)
  runs, compiles = [], []
  for _ in range(case["repeats"]):
    res = sweep_designs(hand, FINGER, stacked, objective=O.workspace_objective(base.grid),
                        candidates=case["candidates"], chunk_size=case["candidates"], key=key,
                        grid=base.grid, r_ref=base.r_max, batch=case["batch"])
    runs.append(res.seconds)
    compiles.append(res.compile_seconds)
  memory = common.memory_snapshot()
  med = float(np.median(runs))
  return {"items": case["n"], "repeats": len(runs),
          "time_s": {"min": min(runs), "median": med, "max": max(runs), "all": runs},
          "compile_s": float(np.median(compiles)), "compile_s_all": compiles,
          "throughput_items_per_s": case["n"] / med,
          "throughput_best_items_per_s": case["n"] / min(runs),
          "time_per_item_s": med / case["n"],
          "scores": res.scores.tolist(), "reachable": res.reachable.tolist(),
          "grid_voxels": int(base.grid.size), "_memory": memory}


def _loop_case(case: dict) -> dict:
  from ftm_jax.design import objective as O
  from ftm_jax.maps import build_map
  hand, key, base = _setup(case)
  ds = designs(hand, case["n"], case["seed"])
  obj = O.workspace_objective(base.grid)

  def one(d):
    m = build_map(O.design_hand(hand, FINGER, d), FINGER, voxel_size=base.voxel_size,
                  grids={FINGER: base.grid}, r_max={FINGER: base.r_max},
                  candidates=case["candidates"], chunk_size=case["candidates"], key=key)
    return O.score_map(m, obj), m

  t0 = time.perf_counter()
  _, m0 = one(ds[0])  # the program, compiled once for every design (they share it)
  first = time.perf_counter() - t0
  walls, runs, scores = [], [], []
  for d in ds:
    t = time.perf_counter()
    s, m = one(d)
    walls.append(time.perf_counter() - t)
    runs.append(m.metadata["run_seconds"])
    scores.append(s)
  memory = common.memory_snapshot()
  total = float(sum(walls))
  return {"items": case["n"], "repeats": 1,
          "time_s": {"min": total, "median": total, "max": total, "all": [total]},
          "per_design_wall_s": {"median": float(np.median(walls)), "all": walls},
          "per_design_run_s": {"median": float(np.median(runs)), "all": runs},
          "first_call_s": first, "compile_s": m0.metadata["compile_seconds"],
          "throughput_items_per_s": case["n"] / total,
          "throughput_best_items_per_s": case["n"] / total, "time_per_item_s": total / case["n"],
          "scores": scores, "grid_voxels": int(base.grid.size), "_memory": memory}


def run_case(case: dict) -> dict:
  return common.dispatch(case, {"sweep": _sweep_case, "loop": _loop_case})


def add_arguments(p) -> None:
  p.add_argument("--sizes", type=int, nargs="+", help="numbers of designs K (default 1 8 64)")
  p.add_argument("--voxel-size", dest="voxel_size", type=float, default=None, help="m (0.002)")
  p.add_argument("--candidates", type=int, default=None, help="candidates per design (2^14)")
  p.add_argument("--batch", type=int, default=None, help="designs per vmap batch (8)")
  p.add_argument("--loop-designs", dest="loop_designs", type=int, default=None,
                 help="designs of the build_map loop baseline (8)")


def _label(c: dict) -> str:
  return f"ftm_jax/sweep K={c['n']}" if c["kind"] == "sweep" else "build_map loop"


def _entry(r: dict) -> dict:
  c = r["case"]
  e = {"name": _label(c), "label": c.get("label"), "n": c["n"], "items_unit": "maps (designs)",
       "candidates_per_map": c["candidates"], "voxel_size": c["voxel_size"]}
  if c["kind"] == "sweep":
    e["batch"] = c["batch"]
  if "error" in r:
    e["error"] = r["error"]
    return e
  common.copy_fields(e, r, common.TIMING_FIELDS + ("compile_s_all", "scores", "reachable",
                                                   "grid_voxels", "per_design_wall_s",
                                                   "per_design_run_s") + common.WORKER_FIELDS)
  e.update(common.peak_memory_fields(r))
  return e


def main(args) -> list:
  p = common.plan(args, FULL, QUICK,
                  ("sizes", "voxel_size", "candidates", "batch", "loop_designs", "repeats"))
  p["seed"] = args.seed
  started, load0 = common.utc_now(), common.load_average()
  print(f"[sweep] plan: {p}", flush=True)
  base = dict(voxel_size=p["voxel_size"], candidates=p["candidates"], seed=p["seed"],
              repeats=p["repeats"])
  cases = [dict(base, kind="sweep", n=k, batch=p["batch"], label=f"sweep K={k}")
           for k in p["sizes"]]
  cases.append(dict(base, kind="loop", n=p["loop_designs"], label="build_map loop"))
  results = common.run_cases(MODULE, cases, x64=False, isolate=not args.quick, timeout_s=3000)
  device = common.device_tag(args, results)
  entries = [_entry(r) for r in results]
  timed = [e for e in entries if e["name"].startswith("ftm_jax/")]
  loop = [e for e in entries if e["name"] == "build_map loop"]
  comparisons = [common.compare(e, loop[0]) for e in timed
                 if e.get("throughput_items_per_s") and loop[0].get("throughput_items_per_s")]
  headline = {f"maps_per_s_K={e['n']}": e["throughput_items_per_s"] for e in timed
              if "throughput_items_per_s" in e}
  if loop[0].get("throughput_items_per_s"):
    headline["maps_per_s_build_map_loop"] = loop[0]["throughput_items_per_s"]
  # the sweep's scores against the loop's for the designs both scored (the same seed: same designs)
  errs = [abs(a - b) / max(abs(b), 1e-30) for e in timed if "scores" in e
          for a, b in zip(e["scores"], loop[0].get("scores", []))]
  if errs:
    headline["max_relative_score_difference_vs_loop"] = max(errs)
    headline["scores_agree_1e-5"] = max(errs) <= 1e-5
  payload = common.header(NAME, args, results, started, load0)
  payload.update({
      "sizes": p,
      "workload": {"hand": "ftm_jax.hand.model.load_hand('shadow')", "finger": FINGER,
                   "items": "one design's map (candidates -> kinematics, metrics, voxel "
                            "selection) and its workspace score",
                   "designs": "moment arms and f_max scaled by U[0.7, 1.3] factors (seed)"},
      "baselines_dtype": "f32",
      "cases": timed + loop,
      "comparisons": comparisons,
      "comparison_note": "ratio = sweep maps/s over the build_map loop's (one map per design, the "
                         "program compiled once before the timing), measured in this run",
      "headline": headline,
  })
  return [common.write_and_report(NAME, device, "f32", payload, "maps/s", 24)]
