"""Grasps that hold: eq. 32 vs wrench quality vs the standard swarm, verified and simulated.

Three objects (:func:`ftm_jax.grasp.sphere_problem`: 25 mm sphere, :func:`box_problem`: 40 x 50 x
40 mm box grasped across x, :func:`cylinder_problem`: r 20 mm, half-height 30 mm cylinder), thumb,
index and middle finger of the bundled Shadow Hand, maps at ``--voxel-size`` (4 mm) with
``--map-candidates`` (2^15) configurations per finger (built once, cached, or ``--maps``). For each
object and seed, three searches, all with the hand (collision penalties at the stored poses; the
best answers verified best first, the first that passes returned, :func:`optimize_grasp`'s
``finish``):

* ``eq32``: ``optimize_grasp(..., quality="ftm")``, the paper's objective by gradient search;
* ``wrench``: ``optimize_grasp(..., quality="wrench")``, the wrench quality (friction pyramid of 8
  edges, mu 0.5, the fingers' tendon-limited force polytopes; N);
* ``swarm``: :func:`standard_swarm` (inertia 0.7, c1 = c2 = 1.5, 64 particles per assignment) on
  eq. 32, the same verification.

Per run: whether the answer passed verification (IK to the exact contacts, reach, joint limits,
MuJoCo collisions, direct vs map quality, weight resisted), then the best answer (verified or, when
none passed, the best failed one) held in MuJoCo under gravity in six directions with a growing
disturbance (:func:`simulate_grasp`): held or not, and the largest disturbance held (the smallest
over the six directions, N); the wrench quality at the IK poses and eq. 32 at the map, so the two
objectives can be compared on the same answers; the search's wall time (with verification; the
first seed of each object and method includes compilation: ``compiled_in_run``).

Time to best (no hand: the paper's eq. 32 alone, as the issue measured it), sphere, per seed: the
standard swarm's best ``p`` and its time to reach it (its best-so-far record x its per-iteration
time), the gradient search's time to reach ``p`` (first step whose best-so-far reaches ``p``, x its
per-step time); ratio = gradient / swarm, median over seeds (both warm: each program is run once
before timing). Per-step times are the run's wall time over its steps (uniform steps).

Writes ``benchmarks/results/grasp-hold-cpu-f32.json``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

from benchmarks import common

NAME = "grasp-hold"
FINGERS = ("thumb", "index", "middle")


def _maps(voxel: float, candidates: int, src: str | None):
  import jax
  from ftm_jax.hand.model import load_hand
  from ftm_jax.maps import build_map, load_maps, save_maps
  d = Path(src) if src else (Path.home() / ".cache" / "ftm_jax" / "bench_grasp_hold"
                              / f"shadow-{voxel * 1000:g}mm-{candidates}-key0")
  if d.is_dir() and all((d / f"{n}.npz").exists() for n in FINGERS):
    m = load_maps(d)
    return {n: m[n] for n in FINGERS}, str(d), None
  t0 = time.perf_counter()
  m = build_map(load_hand("shadow"), list(FINGERS), voxel_size=voxel, candidates=candidates,
                key=jax.random.key(0), chunk_size=1 << 13)
  secs = time.perf_counter() - t0
  save_maps(m, d)
  return m, str(d), secs


def _reach_time(best_so_far, target, seconds, rel=1e-6):
  """Seconds until ``best_so_far`` first reaches ``target`` (uniform steps), or None."""
  import numpy as np
  b = np.asarray(best_so_far, np.float64)
  hit = np.flatnonzero(b >= target * (1 - rel))
  if hit.size == 0 or not target > 0:
    return None
  return float(seconds * (hit[0] + 1) / len(b))


def _ratio_headline(ttb: list) -> dict:
  """Median over seeds of the time-to-best ratio, a seed whose gradient search never reached the
  swarm's best counting as an infinite ratio (None in JSON when the median is one of those)."""
  ratios = [t["ratio"] if t["ratio"] is not None else float("inf") for t in ttb]
  med = statistics.median(ratios) if ratios else None
  reached = [t["ratio"] for t in ttb if t["ratio"] is not None]
  return {"time_to_best_ratio_median": med if med is None or med != float("inf") else None,
          "time_to_best_ratio_median_note": "a seed whose gradient search never reached the "
          "swarm's best counts as infinite; None: the median is such a seed",
          "time_to_best_reached": f"{len(reached)} of {len(ttb)} seeds",
          "time_to_best_ratio_of_reached_seeds": reached}


def run(args) -> dict:
  import jax
  import numpy as np
  from ftm_jax.grasp import (box_problem, cylinder_problem, optimize_grasp, sphere_problem,
                             standard_swarm, verify_grasp)
  from ftm_jax.hand.model import load_hand

  hand = load_hand("shadow")
  maps, maps_src, built_s = _maps(args.voxel_size, args.map_candidates, args.maps)
  problems = {"sphere": sphere_problem(), "box": box_problem(), "cylinder": cylinder_problem()}
  budget = dict(starts=args.starts, steps=args.steps)
  methods = {
      "eq32": lambda p, k: optimize_grasp(maps, p, key=k, hand=hand, quality="ftm", **budget),
      "wrench": lambda p, k: optimize_grasp(maps, p, key=k, hand=hand, quality="wrench", **budget),
      "swarm": lambda p, k: standard_swarm(maps, p, key=k, hand=hand,
                                           iterations=args.swarm_iterations),
  }
  # time to best first (the headline), eq. 32 alone (no hand), sphere
  prob = problems["sphere"]
  grad = lambda k: optimize_grasp(maps, prob, key=k)
  swarm = lambda k: standard_swarm(maps, prob, key=k, iterations=args.swarm_iterations)
  grad(jax.random.key(99))
  swarm(jax.random.key(99))
  ttb = []
  for seed in range(args.ttb_seeds):
    k = jax.random.key(seed)
    t0 = time.perf_counter()
    s = swarm(k)
    t_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    g = grad(k)
    t_g = time.perf_counter() - t0
    p = float(np.max(s.best_so_far))
    t_swarm = _reach_time(s.best_so_far, p, t_s)
    t_grad = _reach_time(g.best_so_far, p, t_g)
    ttb.append({"seed": seed, "swarm_best": p, "swarm_s": t_s, "swarm_time_to_best_s": t_swarm,
                "gradient_best": float(np.max(g.best_so_far)), "gradient_s": t_g,
                "gradient_time_to_swarm_best_s": t_grad,
                "ratio": None if t_grad is None or not t_swarm else t_grad / t_swarm})
    print(f"time to best seed {seed}: swarm {p:.5g} in {t_swarm:.3g} s (run {t_s:.2f} s), "
          f"gradient best {ttb[-1]['gradient_best']:.5g}, reaches swarm's in "
          f"{t_grad if t_grad is None else round(t_grad, 3)} s -> ratio {ttb[-1]['ratio']}",
          flush=True)
  runs = []
  for obj, prob in problems.items():
    for meth, fn in methods.items():
      for seed in range(args.seeds):
        t0 = time.perf_counter()
        res = fn(prob, jax.random.key(seed))
        wall = time.perf_counter() - t0
        best = res if res.feasible else (res.alternatives[0] if res.alternatives else None)
        entry = {"object": obj, "method": meth, "seed": seed, "search_s": wall,
                 "compiled_in_run": seed == 0, "verified": bool(res.feasible),
                 "status": None if best is None or best.verification is None
                 else best.verification.status}
        if best is not None and best.pose is not None:
          t1 = time.perf_counter()  # the searches' defaults: the same tolerances and wrench LP
          v = verify_grasp(hand, maps, prob, best, simulate=True)
          sim = v.simulation
          entry.update(
              simulate_s=time.perf_counter() - t1, held=bool(sim.held),
              largest_disturbance_n=float(sim.largest_disturbance), sim_status=sim.status,
              held_directions=[d.direction for d in sim.directions if d.held],
              eq32_map=float(v.objective_map), eq32_direct=float(v.objective_direct),
              wrench_ik_n=float(v.hold.quality) if v.hold is not None else None,
              wrench_stored_n=None if best.wrench is None else float(best.wrench),
              weight_held=bool(v.hold.holds_weight) if v.hold is not None else None,
              assignment=best.assignment)
        else:
          entry.update(held=False, largest_disturbance_n=0.0, no_pose=True)
        runs.append(entry)
        common.write_result(NAME + "-partial", "cpu", "f32", {"runs": runs, "time_to_best": ttb})
        print(f"{obj:8s} {meth:6s} seed {seed}: verified {entry['verified']}, held "
              f"{entry['held']}, disturbance {entry['largest_disturbance_n']:.3g} N, "
              f"eq32 {entry.get('eq32_map', 0):.4g}, wrench {entry.get('wrench_ik_n') or 0:.4g} N, "
              f"{wall:.1f} s | {entry['status']}", flush=True)

  summary = {}
  for obj in problems:
    for meth in methods:
      rs = [r for r in runs if r["object"] == obj and r["method"] == meth]
      warm = [r["search_s"] for r in rs if not r["compiled_in_run"]]
      summary[f"{obj}/{meth}"] = {
          "runs": len(rs), "verified_fraction": sum(r["verified"] for r in rs) / len(rs),
          "held_fraction": sum(r["held"] for r in rs) / len(rs),
          "largest_disturbance_n_median": statistics.median(r["largest_disturbance_n"]
                                                            for r in rs),
          "largest_disturbance_n_max": max(r["largest_disturbance_n"] for r in rs),
          "time_per_grasp_s_warm_median": statistics.median(warm) if warm else None,
          "time_per_grasp_s_first": rs[0]["search_s"]}
  for meth in methods:
    rs = [r for r in runs if r["method"] == meth]
    summary[f"all/{meth}"] = {
        "runs": len(rs), "verified_fraction": sum(r["verified"] for r in rs) / len(rs),
        "held_fraction": sum(r["held"] for r in rs) / len(rs),
        "largest_disturbance_n_median": statistics.median(r["largest_disturbance_n"] for r in rs)}
  # where the objectives disagree: per object and seed, the eq. 32 answer vs the wrench answer
  disagree = []
  for obj in problems:
    for seed in range(args.seeds):
      a = next(r for r in runs if r["object"] == obj and r["method"] == "eq32" and r["seed"] == seed)
      b = next(r for r in runs if r["object"] == obj and r["method"] == "wrench"
               and r["seed"] == seed)
      if "eq32_map" in a and "eq32_map" in b:
        disagree.append({"object": obj, "seed": seed,
                         "eq32_answer": {"eq32_map": a["eq32_map"], "wrench_ik_n": a["wrench_ik_n"],
                                         "held": a["held"]},
                         "wrench_answer": {"eq32_map": b["eq32_map"], "wrench_ik_n": b["wrench_ik_n"],
                                           "held": b["held"]}})

  headline = {**_ratio_headline(ttb),
      **{f"{k}_{f}": v[f] for k, v in summary.items() if k.startswith("all/")
         for f in ("verified_fraction", "held_fraction")}}
  return {"maps": maps_src, "maps_built_s": built_s, "settings": vars(args), "runs": runs,
          "summary": summary, "objectives_compared": disagree, "time_to_best": ttb,
          "headline": headline}


def main(argv=None) -> Path:
  p = argparse.ArgumentParser(prog="python -m benchmarks.bench_grasp_hold", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--voxel-size", type=float, default=0.004)
  p.add_argument("--map-candidates", type=int, default=1 << 15)
  p.add_argument("--maps", default=None, help="directory of saved thumb/index/middle maps")
  p.add_argument("--seeds", type=int, default=2, help="seeds per object and method (2)")
  p.add_argument("--ttb-seeds", type=int, default=3, help="seeds of the time-to-best runs (3)")
  p.add_argument("--starts", type=int, default=24, help="gradient starts (24)")
  p.add_argument("--steps", type=int, default=100, help="gradient ascent steps (100)")
  p.add_argument("--swarm-iterations", type=int, default=1000)
  args = p.parse_args(argv)
  started, load0 = common.utc_now(), common.load_average()
  t0 = time.perf_counter()
  body = run(args)
  import jax
  payload = {"date": common.utc_now(), "started": started,
             "command": "python -m benchmarks.bench_grasp_hold " + " ".join(sys.argv[1:]),
             "machine": common.machine_info([{"platform": d.platform, "device_kind": d.device_kind}
                                             for d in jax.devices()]),
             "jax_backend": jax.default_backend(), "versions": common.versions(),
             "source": common.source_info(),
             "load_average": {"start": load0, "end": common.load_average(),
                              "cores": os.cpu_count(),
                              "note": "well above the core count: other processes competed"},
             "memory": common.memory_snapshot(), "wall_s": time.perf_counter() - t0, **body}
  path = common.write_result(NAME, "cpu", "f32", payload)
  print(f"wrote {path}")
  return path


if __name__ == "__main__":
  main()
