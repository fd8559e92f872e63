"""Grasp search benchmark: gradient search vs the paper's particle swarm on the Sec. V sphere example.

The paper's example (Sec. V, Fig. 7): a 25 mm sphere, three contacts (:func:`ftm_jax.grasp.sphere_problem`),
thumb, index and middle finger of the bundled Shadow Hand, maps at ``--voxel-size`` (default 2 mm)
with ``--map-candidates`` quasi-random configurations per finger (default 2^20), built once (or loaded
from ``--maps``, or from the cache directory of an earlier run).

Per seed (``--seeds``, default 5), in one worker process (compilation excluded: every program is
called once before timing):

* ``pso``: :func:`ftm_jax.grasp.pso_grasp` with its defaults (one swarm of 64 particles per
  assignment, 6 assignments, 1000 iterations, inertia 0.9 -> 0.4, c1 = c2 = 2): best feasible
  eq. 32 objective ``p`` and median wall time ``T_pso`` over ``--repeats`` runs;
* ``adam``: :func:`ftm_jax.grasp.optimize_grasp` with its defaults: objective and median wall time;
* time to PSO's best: the first step ``k`` at which the gradient search's best-so-far reaches ``p``
  (its phase table is prefix-consistent, so the run stopped after ``k`` steps, ``stop_after=k``, is
  exactly that run's beginning); the median wall time of that stopped run. If the full run does not
  reach ``p``, it is restarted with further keys (``fold_in(key, r)``, at most ``--restarts``) and
  the wall times of the full runs before the one that reaches are added (a restart strategy's cost).

Headline: median over seeds of the time to PSO's best, median PSO time, their ratio (the issue's goal:
at most 1/10), both methods' objectives, and in how many seeds the gradient search reached PSO's best.
Both methods are timed on the same machine in the same process, alternately.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

from benchmarks import common

NAME = "grasp"
MODULE = "benchmarks.bench_grasp"

FULL = dict(voxel_size=0.002, map_candidates=1 << 20, seeds=5, repeats=5, restarts=3)
QUICK = dict(voxel_size=0.004, map_candidates=1 << 15, seeds=2, repeats=2, restarts=1)
FINGERS = ("thumb", "index", "middle")


def _cache_dir(voxel_size: float, candidates: int) -> Path:
  return (Path.home() / ".cache" / "ftm_jax" / "bench_grasp"
          / f"shadow-{'-'.join(FINGERS)}-{voxel_size * 1000:g}mm-{candidates}-key0")


def _maps(case: dict):
  """The benchmark's maps: ``case['maps']`` if given, else the cache, else built (and cached)."""
  import jax
  from ftm_jax.hand.model import load_hand
  from ftm_jax.maps import build_map, load_maps, save_maps

  src = Path(case["maps"]) if case.get("maps") else _cache_dir(case["voxel_size"],
                                                               case["map_candidates"])
  if src.is_dir() and all((src / f"{n}.npz").exists() for n in FINGERS):
    maps = load_maps(src)
    return {n: maps[n] for n in FINGERS}, str(src), None
  hand = load_hand("shadow")
  t0 = time.perf_counter()
  maps = build_map(hand, list(FINGERS), voxel_size=case["voxel_size"],
                   candidates=case["map_candidates"], key=jax.random.key(0))
  build_s = time.perf_counter() - t0
  save_maps(maps, src, overwrite=True)
  return maps, str(src), build_s


def _timed(fn, repeats: int):
  times, out = [], None
  for _ in range(repeats):
    t = time.perf_counter()
    out = fn()
    times.append(time.perf_counter() - t)
  return out, times


def _compare_case(case: dict) -> dict:
  import jax
  import numpy as np
  from ftm_jax.grasp import optimize_grasp, pso_grasp, sphere_problem

  maps, src, build_s = _maps(case)
  problem = sphere_problem(0.025, FINGERS)
  reps = case["repeats"]
  # compile both programs (and the stopped-run variant, the same program) before timing anything
  t0 = time.perf_counter()
  optimize_grasp(maps, problem, key=jax.random.key(0))
  adam_compile = time.perf_counter() - t0
  t0 = time.perf_counter()
  pso_grasp(maps, problem, key=jax.random.key(0))
  pso_compile = time.perf_counter() - t0
  seeds = []
  for s in range(case["seeds"]):
    key = jax.random.key(1000 + s)
    pso, pso_t = _timed(lambda: pso_grasp(maps, problem, key=key), reps)
    adam, adam_t = _timed(lambda: optimize_grasp(maps, problem, key=key), reps)
    target = pso.objective
    entry = {"seed": 1000 + s, "pso_objective": pso.objective, "pso_feasible": pso.feasible,
             "pso_time_s": {"median": statistics.median(pso_t), "min": min(pso_t), "all": pso_t},
             "pso_assignment": pso.assignment, "adam_objective": adam.objective,
             "adam_assignment": adam.assignment,
             "adam_time_s": {"median": statistics.median(adam_t), "min": min(adam_t),
                             "all": adam_t},
             "adam_total_steps": adam.info["total_steps"]}
    # time to PSO's best, restarting with further keys if needed
    spent, reached = 0.0, None
    for r in range(case["restarts"] + 1):
      k_r = key if r == 0 else jax.random.fold_in(key, r)
      full = adam if r == 0 else optimize_grasp(maps, problem, key=k_r)
      hit = np.flatnonzero(full.best_so_far >= target)
      if target > 0 and len(hit):
        k = int(hit[0])
        stopped, st_t = _timed(lambda: optimize_grasp(maps, problem, key=k_r, stop_after=k), reps)
        while stopped.objective < target and k < full.info["total_steps"]:  # float rounding
          k += 1
          stopped, st_t = _timed(lambda: optimize_grasp(maps, problem, key=k_r, stop_after=k),
                                 reps)
        reached = {"restarts": r, "step": k, "objective": stopped.objective,
                   "stopped_run_time_s": {"median": statistics.median(st_t), "min": min(st_t),
                                          "all": st_t},
                   "earlier_full_runs_s": spent,
                   "time_to_pso_best_s": spent + statistics.median(st_t)}
        break
      if target <= 0:
        break
      spent += statistics.median(adam_t)
    entry["reached_pso_best"] = reached is not None
    entry["time_to_pso_best"] = reached
    if reached:
      entry["ratio_to_pso_time"] = reached["time_to_pso_best_s"] / statistics.median(pso_t)
    seeds.append(entry)
  return {"maps": src, "map_build_s": build_s, "voxel_size": case["voxel_size"],
          "map_candidates": case["map_candidates"],
          "map_voxels": {n: maps[n].num_reachable for n in FINGERS},
          "compile_s": {"adam": adam_compile, "pso": pso_compile},
          "adam_config": {k: v for k, v in adam.info.items() if k != "seconds"},
          "pso_config": {k: v for k, v in pso.info.items() if k != "seconds"},
          "seeds": seeds}


def run_case(case: dict) -> dict:
  return common.dispatch(case, {"compare": _compare_case})


# ----------------------------------------------------------------------------------- orchestration

def add_arguments(p) -> None:
  p.add_argument("--voxel-size", type=float, help="map voxel edge in metres (0.002)")
  p.add_argument("--map-candidates", type=int, help="map configurations per finger (2^20)")
  p.add_argument("--maps", default=None, help="directory of saved thumb/index/middle maps")
  p.add_argument("--seeds", type=int, help="seeds (5)")
  p.add_argument("--restarts", type=int, help="gradient restarts allowed per seed (3)")


def _headline(seeds: list) -> dict:
  med = lambda xs: statistics.median(xs) if xs else None
  reached = [s for s in seeds if s.get("reached_pso_best")]
  t_reach = [s["time_to_pso_best"]["time_to_pso_best_s"] for s in reached]
  t_pso = [s["pso_time_s"]["median"] for s in seeds]
  h = {"seeds": len(seeds), "gradient_reached_pso_best": len(reached),
       "median_time_to_pso_best_s": med(t_reach), "median_pso_time_s": med(t_pso),
       "median_adam_full_time_s": med([s["adam_time_s"]["median"] for s in seeds]),
       "median_pso_objective": med([s["pso_objective"] for s in seeds]),
       "median_adam_objective": med([s["adam_objective"] for s in seeds]),
       "best_pso_objective": max(s["pso_objective"] for s in seeds),
       "best_adam_objective": max(s["adam_objective"] for s in seeds),
       "median_ratio_time_to_pso_best_over_pso_time": med(
           [s["ratio_to_pso_time"] for s in reached])}
  if h["median_time_to_pso_best_s"] and h["median_pso_time_s"]:
    h["ratio_of_medians"] = h["median_time_to_pso_best_s"] / h["median_pso_time_s"]
  h["goal"] = "gradient reaches PSO's best objective in <= 1/10 of PSO's wall time"
  h["goal_met"] = bool(len(reached) == len(seeds) and h.get("ratio_of_medians") is not None
                       and h["ratio_of_medians"] <= 0.1)
  return h


def main(args) -> list:
  p = common.plan(args, FULL, QUICK,
                  ("voxel_size", "map_candidates", "seeds", "restarts", "repeats"))
  started, load0 = common.utc_now(), common.load_average()
  case = dict(kind="compare", label=f"adam vs pso, {p['voxel_size'] * 1000:g} mm maps",
              maps=getattr(args, "maps", None), **p)
  print(f"[grasp] plan: {p}", flush=True)
  results = common.run_cases(MODULE, [case], x64=False, isolate=True, timeout_s=3600.0)
  device = common.device_tag(args, results)
  r = results[0]
  payload = common.header(NAME, args, results, started, load0)
  payload.update({
      "sizes": p,
      "workload": {"problem": "ftm_jax.grasp.sphere_problem(0.025, ('thumb', 'index', 'middle'))",
                   "hand": "ftm_jax.hand.model.load_hand('shadow')",
                   "objective": "eq. 32 (product of the maps' interpolated FtM) s.t. eq. 33",
                   "adam": "ftm_jax.grasp.optimize_grasp defaults",
                   "pso": "ftm_jax.grasp.pso_grasp defaults",
                   "time_to_pso_best": "wall time of optimize_grasp(stop_after=k), k the first step "
                                       "whose best-so-far reaches PSO's best (plus full runs of "
                                       "earlier restarts, if any)"},
  })
  if "error" in r:
    payload["error"] = r["error"]
  else:
    payload["result"] = {k: v for k, v in r.items() if k not in ("case",)}
    payload["headline"] = _headline(r["seeds"])
  path = common.write_result(NAME, device, "f32", payload)
  print(f"[grasp] wrote {path}")
  if "headline" in payload:
    for k, v in payload["headline"].items():
      print(f"    {k}: {v:.4g}" if isinstance(v, float) else f"    {k}: {v}")
    for s in r["seeds"]:
      t = s["time_to_pso_best"]
      print(f"    seed {s['seed']}: pso {s['pso_objective']:.1f} in {s['pso_time_s']['median']:.3f} s"
            f"; adam {s['adam_objective']:.1f} in {s['adam_time_s']['median']:.3f} s; "
            + (f"reached pso's best at step {t['step']} (restarts {t['restarts']}) in "
               f"{t['time_to_pso_best_s']:.4f} s" if t else "did not reach pso's best"))
  return [path]


if __name__ == "__main__":  # ``python -m benchmarks.bench_grasp`` until ``grasp`` is registered
  import argparse
  import sys
  from benchmarks.__main__ import _common_arguments
  parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_grasp", description=__doc__)
  _common_arguments(parser)
  add_arguments(parser)
  main(parser.parse_args())
  sys.exit(0)
