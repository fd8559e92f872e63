"""Maps of MJCF tendon hands: C(q) from the tendons' paths against a constant typed C, same model.

Cases (each in a fresh subprocess, which also gives its peak memory):

* ``ftm_jax/map C(q) menagerie``: ``build_map`` of the Menagerie Shadow Hand driven by its own MJCF
  tendons and actuators (``assets/examples/menagerie_shadow_mjcf.toml``, ``coupling = "mjcf"``):
  every candidate also runs MJX's tendon step (lengths and ``ten_J``), and C(q) = -ten_J^T enters
  the metrics per candidate, in the finger's independent coordinates.
* ``constant C menagerie`` (the baseline): the same MJCF and fingers with the paper's typed constant
  C (``assets/examples/menagerie_shadow_hand.toml``): no tendon step. Same candidate count, chunk,
  voxel size and seed, measured in the same run.
* ``ftm_jax/map C(q) aero``: the Tetheria Aero Hand (``assets/examples/tetheria_aero_hand.toml``):
  spatial tendons with cylinder wrapping and side sites, tendon springs (passive bias), equality-coupled
  joints; another hand, so reported beside the others, not as a ratio.

Throughput is finger-candidates per second of the compiled map program (``run_seconds``), median over
the repeats after a first (compiling) call.
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks import common

NAME = "tendon"
MODULE = "benchmarks.bench_tendon"

SPECS = {"menagerie_mjcf": "assets/examples/menagerie_shadow_mjcf.toml",
         "menagerie_typed": "assets/examples/menagerie_shadow_hand.toml",
         "aero": "assets/examples/tetheria_aero_hand.toml"}
LABELS = {"menagerie_mjcf": "ftm_jax/map C(q) menagerie", "menagerie_typed": "constant C menagerie",
          "aero": "ftm_jax/map C(q) aero"}

FULL = dict(voxel_size=0.002, candidates=1 << 18, chunk=1 << 14, repeats=3,
            fingers=["index", "thumb"])
QUICK = dict(voxel_size=0.004, candidates=1 << 12, chunk=1 << 12, repeats=1, fingers=["index"])


def _map_case(case: dict) -> dict:
  import jax
  from ftm_jax.hand.model import load_hand
  from ftm_jax.maps import build_map

  hand = load_hand(str(common.ROOT / SPECS[case["spec"]]))
  fingers = [f for f in case["fingers"] if f in hand.fingers]
  kw = dict(voxel_size=case["voxel_size"], candidates=case["candidates"],
            chunk_size=case["chunk"], key=jax.random.key(case["seed"]))
  t0 = time.perf_counter()
  first = build_map(hand, fingers, **kw)
  first_wall = time.perf_counter() - t0
  runs, walls = [], []
  for _ in range(case["repeats"]):
    t = time.perf_counter()
    maps = build_map(hand, fingers, **kw)
    walls.append(time.perf_counter() - t)
    runs.append(next(iter(maps.values())).metadata["run_seconds"])
  memory = common.memory_snapshot()
  meta = next(iter(first.values())).metadata
  evaluated = int(meta["evaluated"]) * len(maps)
  med = float(np.median(runs))
  per_finger = {n: {"reachable_voxels": int(m.num_reachable), "ftm_max": float(np.max(m.ftm)),
                    "fi_max": float(np.max(m.fi)), "actuation": hand.finger(n).spec.actuation}
                for n, m in maps.items()}
  return {"fingers": fingers, "items": evaluated, "repeats": len(runs),
          "time_s": {"min": min(runs), "median": med, "max": max(runs), "all": runs},
          "wall_s": {"median": float(np.median(walls)), "all": walls},
          "first_call_s": first_wall, "compile_s": meta["compile_seconds"],
          "throughput_items_per_s": evaluated / med,
          "throughput_best_items_per_s": evaluated / min(runs),
          "time_per_item_s": med / evaluated, "per_finger": per_finger,
          "dtype": meta["dtype"], "_memory": memory}


def run_case(case: dict) -> dict:
  return common.dispatch(case, {"map": _map_case})


def add_arguments(p) -> None:
  p.add_argument("--candidates", type=int, default=None, help="candidates per finger (2^18)")
  p.add_argument("--voxel-size", dest="voxel_size", type=float, default=None, help="metres (0.002)")
  p.add_argument("--chunk", type=int, default=None, help="candidates per chunk (2^14)")


def _entry(r: dict) -> dict:
  c = r["case"]
  e = {"name": LABELS[c["spec"]], "label": c.get("label"), "n": c["candidates"],
       "spec": SPECS[c["spec"]], "fingers": c["fingers"], "voxel_size": c["voxel_size"],
       "chunk": c["chunk"]}
  if "error" in r:
    e["error"] = r["error"]
    return e
  common.copy_fields(e, r, common.TIMING_FIELDS + ("per_finger", "wall_s", "dtype")
                     + common.WORKER_FIELDS)
  e["fingers"] = r["fingers"]
  e.update(common.peak_memory_fields(r))
  e["items_unit"] = "finger candidates (configuration -> kinematics, metrics, voxel selection)"
  return e


def main(args) -> list:
  p = common.plan(args, FULL, QUICK, ("candidates", "voxel_size", "chunk", "repeats"))
  p["seed"] = args.seed
  started, load0 = common.utc_now(), common.load_average()
  print(f"[tendon] plan: {p}", flush=True)
  base = dict(kind="map", voxel_size=p["voxel_size"], candidates=p["candidates"], chunk=p["chunk"],
              repeats=p["repeats"], seed=p["seed"], fingers=p["fingers"])
  cases = [dict(base, spec=s, label=LABELS[s]) for s in ("menagerie_typed", "menagerie_mjcf",
                                                          "aero")]
  results = common.run_cases(MODULE, cases, x64=False, isolate=not args.quick, timeout_s=3000)
  device = common.device_tag(args, results)
  entries = [_entry(r) for r in results]
  baseline = [e for e in entries if e["name"] == LABELS["menagerie_typed"]]
  timed = [e for e in entries if e["name"] == LABELS["menagerie_mjcf"]]
  headline = {}
  if baseline and timed and baseline[0].get("throughput_items_per_s") and \
      timed[0].get("throughput_items_per_s"):
    headline = {"menagerie_cq_finger_candidates_per_s": timed[0]["throughput_items_per_s"],
                "menagerie_constant_c_finger_candidates_per_s":
                    baseline[0]["throughput_items_per_s"],
                "slowdown_cq_over_constant_c": baseline[0]["throughput_items_per_s"]
                / timed[0]["throughput_items_per_s"]}
  payload = common.header(NAME, args, results, started, load0)
  payload.update({
      "sizes": p,
      "workload": {"items": "one finger candidate: sampled configuration, MJX kinematics (+ tendon "
                            "step and C(q) for coupling='mjcf'), FI/DMI/JLI, voxel selection",
                   "note": "both Menagerie cases load the same MJCF; only the spec's coupling "
                           "differs (typed constant C vs the MJCF's tendons)"},
      "baselines_dtype": "f32",
      "cases": [e for e in entries if e["name"] != LABELS["menagerie_typed"]] + baseline,
      "comparisons": common.comparisons(timed, baseline),
      "comparison_note": "ratio = C(q) map throughput over the constant-C map's, same MJCF, "
                         "fingers, candidates and seed, measured in this run (ratio < 1: slower)",
      "headline": headline,
  })
  return [common.write_and_report(NAME, device, "f32", payload, "finger-candidates/s", 28)]
