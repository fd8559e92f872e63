"""Online pose lookup benchmark: best_pose latency for 1 and 1,000 fingertip targets (after compile).

The bundled Shadow Hand's index finger, its map built in the worker (``build_map``: paper voxel 2 mm,
2^18 quasi-random candidates, key 0; ``--quick``: 4 mm, 2^15). ``ftm_jax.maps.pose.best_pose`` looks up
each target's voxel, refines its stored best configuration by at most ``--iterations`` DLS steps
(stopping once every target is within 1 um or has stalled) and evaluates FI, DMI, JLI and FtM there.

Targets, fixed by ``--seed``:

* ``fk``: fingertips of random configurations within the joint limits (MuJoCo C API,
  :func:`ftm_jax.hand.mujoco_c.mujoco_kinematics`), kept where the voxel is reachable: reachable by
  construction (online use: a grasp planner asks for points the finger can reach);
* ``uniform``: uniform points inside random reachable voxels, some of which lie outside the workspace
  (a voxel the workspace only touches): those run the refinement until it stalls.

Cases (all in one worker process, which builds the map once; compile time is reported apart):
``ftm_jax/best_pose`` with T = 1 and T = 1,000 ``fk`` targets, ``ftm_jax/best_pose-uniform`` with
T = 1,000 ``uniform`` targets. Each records the tip errors (max, p99, fraction within 0.1 mm) and the
DLS steps taken.
"""

from __future__ import annotations

import functools

import numpy as np

from benchmarks import common

NAME = "pose"
MODULE = "benchmarks.bench_pose"

FULL = dict(sizes=[1, 1000], voxel_size=0.002, candidates=1 << 18, repeats=20, max_seconds=10.0)
QUICK = dict(sizes=[1, 64], voxel_size=0.004, candidates=1 << 15, repeats=3, max_seconds=2.0)
FINGER = "index"


@functools.lru_cache(maxsize=None)
def _setup(voxel_size: float, candidates: int):
  """The hand and the finger's map (built once per worker process), and the build's timings."""
  import jax
  from ftm_jax.hand.model import load_hand
  from ftm_jax.maps import build_map
  hand = load_hand("shadow")
  mp = build_map(hand, FINGER, voxel_size=voxel_size, candidates=candidates,
                 key=jax.random.key(0), chunk_size=1 << 13)
  return hand, mp


def make_targets(hand, mp, kind: str, n: int, seed: int) -> np.ndarray:
  """(n, 3) targets of the given kind (module docstring), deterministic in ``seed``."""
  rng = np.random.default_rng(seed)
  if kind == "uniform":
    reach = np.argwhere(mp.reachable)
    idx = reach[rng.integers(0, len(reach), n)]
    return mp.origin + mp.voxel_size * (idx + rng.uniform(-0.5, 0.5, idx.shape))
  from ftm_jax.hand.mujoco_c import mujoco_kinematics
  f = hand.finger(FINGER)
  out = []
  while sum(len(o) for o in out) < n:
    q = f.q_min + (f.q_max - f.q_min) * rng.uniform(0.0, 1.0, (4 * n, f.num_joints))
    tips = np.stack([mujoco_kinematics(hand, {FINGER: qk})[FINGER][0] for qk in q])
    vox, inside = mp.voxel_of(tips)
    ok = inside & mp.reachable[tuple(np.clip(vox, 0, np.asarray(mp.shape) - 1).T)]
    out.append(tips[ok])
  return np.concatenate(out)[:n]


def run_case(case: dict) -> dict:
  import jax
  from ftm_jax.maps.pose import best_pose

  hand, mp = _setup(case["voxel_size"], case["candidates"])
  targets = make_targets(hand, mp, case["targets"], case["n"], case["seed"])
  if case["n"] == 1:
    targets = targets[0]
  fn = lambda: best_pose(mp, hand, targets, iterations=case["iterations"])
  res, out, memory = common.measure(fn, case, case["n"])
  out = jax.tree_util.tree_map(np.asarray, out)
  err = np.atleast_1d(out.tip_error)
  reach = np.atleast_1d(out.reachable)
  e = err[reach]
  res["accuracy"] = {
      "targets_reachable_voxel": int(reach.sum()),
      "tip_error_max_m": float(e.max()) if e.size else None,
      "tip_error_p99_m": float(np.quantile(e, 0.99)) if e.size else None,
      "tip_error_median_m": float(np.median(e)) if e.size else None,
      "fraction_within_0.1mm": float(np.mean(e <= 1e-4)) if e.size else None,
      "dls_steps": int(out.steps),
  }
  res["map"] = {"voxel_size_m": mp.voxel_size, "candidates": case["candidates"],
                "reachable_voxels": mp.num_reachable, "shape": list(mp.shape),
                "build_compile_s": mp.metadata.get("compile_seconds"),
                "build_run_s": mp.metadata.get("run_seconds")}
  res["model_dtype"] = str(hand.mjx_model.body_pos.dtype)
  res["_memory"] = memory
  return res


# ----------------------------------------------------------------------------------- orchestration

def add_arguments(p) -> None:
  p.add_argument("--sizes", type=int, nargs="+", help="numbers of targets T (default 1 1000)")
  p.add_argument("--voxel-size", type=float, default=None, help="map voxel edge (m)")
  p.add_argument("--candidates", type=int, default=None, help="map candidates")
  p.add_argument("--iterations", type=int, default=32, help="most DLS steps (32, the default)")


DESCRIPTIONS = {
    "ftm_jax/best_pose": "jit-compiled best_pose: voxel lookup, stored best q, DLS refinement to the "
                         "target (stops when all within 1 um or stalled), FI/DMI/JLI/FtM at the "
                         "refined q; targets reachable by construction (FK of random q)",
    "ftm_jax/best_pose-uniform": "the same for uniform points in reachable voxels (some outside the "
                                 "workspace: those run until the refinement stalls)",
}


def _entry(r: dict) -> dict:
  c = r["case"]
  name = "ftm_jax/best_pose" + ("-uniform" if c["targets"] == "uniform" else "")
  e = {"name": name, "label": c.get("label"), "description": DESCRIPTIONS[name], "n": c["n"],
       "items_unit": "targets"}
  if "error" in r:
    e["error"] = r["error"]
    return e
  # the worker fields but wait_for_idle: the cases share one worker process and its one wait
  common.copy_fields(e, r, common.TIMING_FIELDS + ("accuracy", "map", "model_dtype",
                                                   "rss_before_case_bytes", "memory",
                                                   "load_average", "worker_wall_s"))
  e.update(common.peak_memory_fields(
      r, host_kind="host peak RSS of the worker process (all cases share it)"))
  return e


def main(args) -> list:
  p = common.plan(args, FULL, QUICK,
                  ("sizes", "voxel_size", "candidates", "repeats", "max_seconds"))
  p["seed"], p["iterations"] = args.seed, args.iterations
  started, load0 = common.utc_now(), common.load_average()
  print(f"[pose] plan: {p}", flush=True)
  rep = dict(repeats=p["repeats"], max_seconds=p["max_seconds"], seed=p["seed"],
             voxel_size=p["voxel_size"], candidates=p["candidates"], iterations=p["iterations"])
  cases = [dict(kind="ftm_jax", targets="fk", n=n, label=f"best_pose fk T={n}", **rep)
           for n in p["sizes"]]
  cases += [dict(kind="ftm_jax", targets="uniform", n=max(p["sizes"]),
                 label=f"best_pose uniform T={max(p['sizes'])}", **rep)]
  results = common.run_cases(MODULE, cases, x64=False, isolate=False)
  device = common.device_tag(args, results)
  entries = [_entry(r) for r in results]
  payload = common.header(NAME, args, results, started, load0)
  payload.update({
      "sizes": p,
      "workload": {"hand": "ftm_jax.hand.model.load_hand('shadow')", "finger": FINGER,
                   "items": "one fingertip target: lookup + DLS refinement + metrics",
                   "note": "latency = median wall time of one best_pose call after its first "
                           "(compiling) call; all cases share one worker process and map"},
      "cases": entries,
      "headline": {f"{e['name']} T={e['n']}": {"median_s": e["time_s"]["median"],
                                               "min_s": e["time_s"]["min"],
                                               "tip_error_max_m": e["accuracy"]["tip_error_max_m"],
                                               "fraction_within_0.1mm":
                                                   e["accuracy"]["fraction_within_0.1mm"]}
                   for e in entries if "time_s" in e},
  })
  path = common.write_result(NAME, device, "f32", payload)
  print(f"[pose] wrote {path}")
  for e in entries:
    if "error" in e:
      print(f"    {e['name']:<26} T={e['n']:<6} ERROR")
      continue
    a = e["accuracy"]
    print(f"    {e['name']:<26} T={e['n']:<6} median {e['time_s']['median'] * 1e3:.3g} ms "
          f"(min {e['time_s']['min'] * 1e3:.3g} ms)  compile {e['compile_s']:.3g} s  "
          f"tip error max {a['tip_error_max_m']:.3g} m, within 0.1 mm "
          f"{a['fraction_within_0.1mm']:.3f}, {a['dls_steps']} steps", flush=True)
  return [path]
