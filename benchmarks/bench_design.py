"""Design benchmark: map refinement gains, candidates saved, design gradients, design optimisation.

The bundled Shadow Hand (``ftm_jax.hand.model.load_hand('shadow')``), the paper's specification
(C4/C5 with 10 mm moment arms, tendons 0.5-100 N). Cases (each in a fresh subprocess):

* ``refine`` (f32): whole-hand maps at N, 2N, 4N, 8N, 16N quasi-random candidates (same key, so
  every candidate set contains the smaller ones, same grids); the N map refined by
  :func:`ftm_jax.maps.refine_maps` (forward-mode derivatives, the default, in the full run; central
  differences in the quick one; ``--derivatives jvp central`` for both), and once more through
  ``build_map(..., refine=...)``, checked equal. Per finger (all five): the per-voxel FtM gain of refinement over the random candidates
  alone (mean, median and max relative gain, fraction of voxels improved), and the mean FtM over the
  voxels reachable in every map (all normalised by one R, the largest unrefined map's R_max), from
  which the candidate count an unrefined map needs to match the refined N map (log-linear
  interpolation between the counts) and so the candidates refinement saves.
* ``optimize`` (f32): :func:`ftm_jax.design.optimize_design` of the index finger's moment arms (C4's
  sign pattern, 5-15 mm, their sum fixed at the paper's) for the mean FtM over the whole workspace
  and over a task region under the palm; and of moment arms plus tendon force limits (sum of f_max
  fixed at the paper's 800 N) for the workspace. The best designs are rebuilt with the same
  candidates (the optimiser's own check) and with a fresh candidate set (another key, more
  candidates): the gain on fresh candidates shows that the design is not fitted to one sample.
* ``gradient`` (f64): the design gradient (``jax.grad`` through the compiled map program) of the
  index finger's workspace score w.r.t. moment arms, force limits and link lengths against central
  differences of the score with the candidates fixed, at a generic design (the paper's C4 sits on a
  kink: its one-sided derivatives are recorded too), and the cost of the gradient against the map
  build alone.

Writes ``benchmarks/results/design-<device>-f32.json`` (refine, optimize) and ``...-f64.json``
(gradient).
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks import common

NAME = "design"
MODULE = "benchmarks.bench_design"

FULL = dict(voxel_size=0.004, candidates=1 << 15, factors=[2, 4, 8, 16], iterations=24,
            derivatives=["jvp"], opt_candidates=1 << 14, opt_steps=40, confirm_factor=4,
            grad_candidates=1 << 13, chunk=1 << 14)
QUICK = dict(voxel_size=0.006, candidates=1 << 12, factors=[4], iterations=6,
             derivatives=["central"], opt_candidates=1 << 12, opt_steps=3, confirm_factor=2,
             grad_candidates=1 << 11, chunk=1 << 12)

#: The task region of the optimisation (hand frame, m): a box under the palm (which faces -Z), under
#: its distal half; the objective is the mean FtM at the initial map's reachable voxels inside it.
UNDER_PALM = ((-0.06, -0.02, -0.08), (-0.01, 0.02, -0.04))
ARM_BOUNDS = (0.005, 0.015)


def _jax_setup(case):
  import jax
  common.require_dtype(case["dtype"])
  from ftm_jax.hand.model import load_hand
  return jax, load_hand("shadow")


# -------------------------------------------------------------------------------------- refine

def _equivalent_candidates(counts, means, target):
  """Candidates an unrefined map needs to reach ``target`` mean FtM: log-linear interpolation of
  (log2 count, mean); None above the largest measured count."""
  logs = np.log2(np.asarray(counts, np.float64))
  vals = np.asarray(means, np.float64)
  if target <= vals[0]:
    return float(counts[0])
  for i in range(1, len(vals)):
    if vals[i] >= target:
      t = (target - vals[i - 1]) / (vals[i] - vals[i - 1]) if vals[i] > vals[i - 1] else 1.0
      return float(2.0 ** (logs[i - 1] + t * (logs[i] - logs[i - 1])))
  return None


def _refine_case(case):
  jax, hand = _jax_setup(case)
  from ftm_jax.maps import build_map, compare
  from ftm_jax.maps import refine as R

  n0 = case["candidates"]
  counts = [n0] + [n0 * f for f in case["factors"]]
  key = jax.random.key(case["seed"])
  # every count: the same key (each candidate set contains the smaller ones) and the same grids
  # (build_map sizes them from the key's pre-pass, whatever the count)
  maps, builds = {}, {}
  for n in counts:
    m = build_map(hand, None, voxel_size=case["voxel_size"], candidates=n,
                  chunk_size=min(n, case["chunk"]), key=key)
    maps[n] = m
    meta = next(iter(m.values())).metadata
    builds[n] = {"compile_s": meta["compile_seconds"], "run_s": meta["run_seconds"]}
  refined, timings = {}, {}
  modes = list(case["derivatives"])
  for mode in modes:
    settings = R.RefineSettings(iterations=case["iterations"], derivative=mode)
    t0 = time.perf_counter()
    refined[mode] = R.refine_maps(hand, maps[n0], **settings._asdict())
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    refined[mode] = R.refine_maps(hand, maps[n0], **settings._asdict())
    run = time.perf_counter() - t0
    timings[mode] = {"first_call_s": first, "run_s": run, "compile_s": max(0.0, first - run)}
  # the same through build_map(refine=...): the compiled map and refinement programs are reused
  via = build_map(hand, None, voxel_size=case["voxel_size"], candidates=n0,
                  chunk_size=min(n0, case["chunk"]), key=key,
                  refine=R.RefineSettings(iterations=case["iterations"], derivative=modes[0]))
  same = all(np.array_equal(getattr(via[f], k), getattr(refined[modes[0]][f], k))
             for f in hand.fingers for k in ("q", "ftm", "fi", "dmi", "jli", "radius"))
  fingers = {}
  for f in hand.fingers:
    r_ref = max(maps[n][f].r_max for n in counts)
    out = {"r_ref": r_ref, "voxels": maps[n0][f].num_reachable,
           "joints": len(hand.finger(f).joint_names)}
    for mode in modes:
      out[f"gain_{mode}"] = compare.refinement_gain(maps[n0][f], refined[mode][f])
    labels = {f"N={n}": maps[n][f] for n in counts}
    for mode in modes:
      labels[f"N={n0}+refine[{mode}]"] = refined[mode][f]
    cm = compare.common_voxel_means(labels, r_ref)
    unref = [cm["means"][f"N={n}"] for n in counts]
    out["common_voxels"] = cm["voxels"]
    out["common_means"] = cm["means"]
    for mode in modes:
      eq = _equivalent_candidates(counts, unref, cm["means"][f"N={n0}+refine[{mode}]"])
      out[f"equivalent_candidates_{mode}"] = eq
      out[f"candidates_saved_{mode}"] = None if eq is None else eq - n0
      out[f"candidates_saved_factor_{mode}"] = None if eq is None else eq / n0
    out["equivalent_candidates"] = out[f"equivalent_candidates_{modes[0]}"]
    out["candidates_saved"] = out[f"candidates_saved_{modes[0]}"]
    out["candidates_saved_factor"] = out[f"candidates_saved_factor_{modes[0]}"]
    out["note"] = ("gain_*: per reachable voxel of the N map, refined against random candidates "
                   "alone (same R_max); common_means: mean FtM (DMI normalised by r_ref, the largest "
                   "R_max of the unrefined maps) over the voxels reachable in every map; "
                   "equivalent_candidates: the unrefined map's candidate count that matches the "
                   f"refined N={n0} map's mean (log-linear interpolation; None: more than "
                   f"{counts[-1]}); candidates_saved = equivalent - N")
    fingers[f] = out
  voxels = sum(maps[n0][f].num_reachable for f in hand.fingers)
  return {"counts": counts, "builds": builds, "refine_timings": timings, "fingers": fingers,
          "derivatives": modes, "iterations": case["iterations"], "refined_voxels": voxels,
          "build_map_refine_equals_refine_maps": bool(same),
          "items_per_s": voxels / timings[modes[0]]["run_s"]}


# ------------------------------------------------------------------------------------ optimize

def _optimize_case(case):
  jax, hand = _jax_setup(case)
  from ftm_jax.design import objective as O
  from ftm_jax.design import optimize as opt
  from ftm_jax.maps import build_map

  finger = "index"
  n = case["opt_candidates"]
  key = jax.random.key(case["seed"])
  settings = dict(voxel_size=case["voxel_size"], candidates=n, chunk_size=min(n, case["chunk"]),
                  key=key)
  runs = {
      "moment_arms/workspace": dict(objective="workspace", params=("moment_arms",),
                                    bounds=opt.Bounds(moment_arms=ARM_BOUNDS,
                                                      arm_budget="initial")),
      "moment_arms/under_palm": dict(objective=lambda m: O.box_points(m, *UNDER_PALM),
                                     params=("moment_arms",),
                                     bounds=opt.Bounds(moment_arms=ARM_BOUNDS,
                                                       arm_budget="initial")),
      "moment_arms+f_max/workspace": dict(objective="workspace", params=("moment_arms", "f_max"),
                                          bounds=opt.Bounds(moment_arms=ARM_BOUNDS,
                                                            arm_budget="initial",
                                                            f_max=(20.0, 180.0),
                                                            force_budget="initial")),
  }
  out = {}
  fresh_key = jax.random.key(case["seed"] + 1)
  fresh_n = n * case["confirm_factor"]
  for name, kw in runs.items():
    t0 = time.perf_counter()
    res = opt.optimize_design(hand, finger, steps=case["opt_steps"], learning_rate=0.05, **kw,
                              **settings)
    wall = time.perf_counter() - t0
    fresh = dict(voxel_size=case["voxel_size"], candidates=fresh_n,
                 chunk_size=min(fresh_n, case["chunk"]), key=fresh_key, grids={finger: res.grid})
    m_init = build_map(hand, finger, **fresh)
    m_best = build_map(O.design_hand(hand, finger, res.design), finger,
                       r_max={finger: m_init.r_max}, **fresh)
    s_init, s_best = O.score_map(m_init, res.objective), O.score_map(m_best, res.objective)
    secs = res.history["seconds"]
    out[name] = {
        "params": list(res.params), "steps": case["opt_steps"],
        "bounds": {k: (v if not isinstance(v, tuple) else [np.unique(v[0]).tolist(),
                                                           np.unique(v[1]).tolist()])
                   for k, v in res.bounds.items() if k != "mask"},
        "objective_voxels": int(np.count_nonzero(np.asarray(res.objective.weights))),
        "r_ref": res.r_ref,
        "score_paper": res.rebuilt_initial, "score_optimised": res.rebuilt_final,
        "gain": res.gain, "program_score_paper": res.score_initial,
        "program_score_best": res.score_best,
        "fresh_candidates": {"candidates": fresh_n, "key_seed": case["seed"] + 1,
                             "score_paper": s_init, "score_optimised": s_best,
                             "gain": s_best / s_init - 1 if s_init > 0 else None},
        "within_bounds": opt.within_bounds(res.design, res.bounds),
        "moment_arms_mm": (1000 * np.asarray(res.design.moment_arms)).round(3).tolist(),
        "design_full_precision": {"moment_arms_m": np.asarray(res.design.moment_arms).tolist(),
                                  "f_max_N": np.asarray(res.design.f_max).tolist()},
        "f_max_N": np.asarray(res.design.f_max).round(3).tolist(),
        "history": res.history["score"],
        "first_step_s": secs[0], "step_s_median": float(np.median(secs[1:])) if len(secs) > 1
        else None, "wall_s": wall,
    }
  return {"finger": finger, "candidates": n, "runs": out, "under_palm_box": UNDER_PALM}


# ------------------------------------------------------------------------------------ gradient

def _gradient_case(case):
  jax, hand = _jax_setup(case)
  from ftm_jax.design import objective as O
  from ftm_jax.maps import make_grid, workspace_bounds

  finger = "index"
  n = case["grad_candidates"]
  key = jax.random.key(case["seed"])
  lo, hi = workspace_bounds(hand, [finger], key=jax.random.split(key)[0])[finger]
  grid = make_grid(lo, hi, case["voxel_size"], margin_fraction=0.05)
  obj = O.workspace_objective(grid)
  prog = O.score_program(hand, finger, grid, candidates=n, chunk_size=min(n, case["chunk"]),
                         free=("moment_arms", "f_max", "lengths"))
  d0 = O.initial_design(hand, finger)
  t0 = time.perf_counter()
  (_, aux0), _ = prog.value_and_grad(d0, key, 0.0, obj)
  first = time.perf_counter() - t0
  r_ref = float(aux0.r_max)
  rng = np.random.default_rng(case["seed"])
  design = d0._replace(moment_arms=d0.moment_arms * rng.uniform(0.8, 1.2, d0.moment_arms.shape),
                       f_max=d0.f_max * rng.uniform(0.8, 1.2, d0.f_max.shape),
                       lengths=d0.lengths * rng.uniform(0.95, 1.05, d0.lengths.shape))
  t0 = time.perf_counter()
  (score, aux), grad = prog.value_and_grad(design, key, r_ref, obj)
  jax.block_until_ready(grad)
  vg_run = time.perf_counter() - t0
  steps = {"moment_arms": [1e-3, 1e-4, 1e-5, 1e-6], "f_max": [1e-3, 1e-4, 1e-5, 1e-6],
           "lengths": [1e-5, 1e-6, 1e-7, 1e-8]}
  fields = {}
  for field, hs in steps.items():
    x = np.asarray(getattr(design, field))
    e = x * rng.uniform(0.5, 1.5, x.shape) * rng.choice([-1.0, 1.0], x.shape, p=[0.3, 0.7])
    analytic = float(np.sum(np.asarray(getattr(grad, field)) * e))
    rows = []
    for h in hs:
      (sp, ap), _ = prog.value_and_grad(design._replace(**{field: x + h * e}), key, r_ref, obj)
      (sm, am), _ = prog.value_and_grad(design._replace(**{field: x - h * e}), key, r_ref, obj)
      same = bool(np.array_equal(np.asarray(ap.q), np.asarray(aux.q))
                  and np.array_equal(np.asarray(am.q), np.asarray(aux.q))
                  and np.array_equal(np.asarray(ap.reach), np.asarray(aux.reach))
                  and np.array_equal(np.asarray(am.reach), np.asarray(aux.reach)))
      fd = (float(sp) - float(sm)) / (2 * h)
      rows.append({"step": h, "fd": fd, "rel_err": abs(fd - analytic) / abs(analytic),
                   "same_selection": same})
    ok = [r["rel_err"] for r in rows if r["same_selection"]]
    fields[field] = {"directional_derivative": analytic, "steps": rows,
                     "best_rel_err_same_selection": min(ok) if ok else None}
  # the paper's design: one-sided derivatives of the moment arms along a random direction
  x = d0.moment_arms
  e = x * rng.uniform(0.5, 1.5, x.shape)
  (s0, _), g0 = prog.value_and_grad(d0, key, r_ref, obj)
  h = 1e-6
  (sp, _), _ = prog.value_and_grad(d0._replace(moment_arms=x + h * e), key, r_ref, obj)
  (sm, _), _ = prog.value_and_grad(d0._replace(moment_arms=x - h * e), key, r_ref, obj)
  kink = {"jax_directional": float(np.sum(np.asarray(g0.moment_arms) * e)),
          "forward_difference": (float(sp) - float(s0)) / h,
          "backward_difference": (float(s0) - float(sm)) / h, "step": h,
          "note": "one-sided differences differ: the score has a kink at C4 (its columns are "
                  "linearly dependent in triples, c1 + c5 = c3 + c7 = -2 c4, so facets of the torque "
                  "zonotope coincide and split under a perturbation); jax.grad gives one element "
                  "of the generalised gradient there"}
  value_only = []
  for _ in range(3):
    t0 = time.perf_counter()
    jax.block_until_ready(prog.value_and_grad(design, key, r_ref, obj))
    value_only.append(time.perf_counter() - t0)
  return {"finger": finger, "candidates": n, "voxels": int(np.asarray(aux.reach).sum()),
          "score": float(score), "r_ref": r_ref, "fields": fields, "paper_design_kink": kink,
          "value_and_grad_first_call_s": first, "value_and_grad_run_s": float(np.median(
              value_only + [vg_run])),
          "note": "FD of the compiled program's score (candidates fixed), float64; the tests check "
                  "in float32 that this score equals the rebuilt map's (build_map) and that the "
                  "gradient matches central differences of rebuilt maps"}


def run_case(case: dict) -> dict:
  return common.dispatch(case, {"refine": _refine_case, "optimize": _optimize_case,
                                "gradient": _gradient_case})


# ----------------------------------------------------------------------------------- orchestration

def add_arguments(p) -> None:
  p.add_argument("--cases", nargs="+", choices=("refine", "optimize", "gradient"),
                 default=["refine", "optimize", "gradient"], help="which cases to run")
  p.add_argument("--candidates", type=int, help="candidates N of the refinement case's base map")
  p.add_argument("--voxel-size", type=float, help="voxel edge (m)")
  p.add_argument("--opt-steps", type=int, help="optimiser steps")
  p.add_argument("--factors", type=int, nargs="+",
                 help="refinement case: unrefined maps at N times these factors (default 2 4 8 16)")
  p.add_argument("--iterations", type=int, help="refinement case: gradient steps per voxel")
  p.add_argument("--derivatives", nargs="+", choices=("jvp", "central"),
                 help="refinement case: derivative modes (the first is the headline)")


def _entry(r: dict) -> dict:
  c = r["case"]
  e = {"name": f"ftm_jax/design-{c['kind']}", "label": c.get("label"), "kind": c["kind"]}
  if "error" in r:
    e["error"] = r["error"]
    return e
  e.update({k: v for k, v in r.items() if k not in ("case", "jax")})
  if c["kind"] == "refine":
    t = r["refine_timings"][r["derivatives"][0]]
    e["n"] = r["refined_voxels"]
    e["time_s"] = {"median": t["run_s"]}
    e["throughput_items_per_s"] = r["items_per_s"]
    e["items_unit"] = "voxels refined (all fingers)"
  e["peak_memory_bytes"] = common.peak_memory_bytes(r)
  return e


def _headline(entries) -> dict:
  h = {}
  for e in entries:
    if "error" in e:
      continue
    if e["kind"] == "refine":
      for f, v in e["fingers"].items():
        g = v[f"gain_{e['derivatives'][0]}"]
        h[f"refine_{f}_mean_relative_gain"] = g["mean_relative_gain"]
        h[f"refine_{f}_median_relative_gain"] = g["median_relative_gain"]
        h[f"refine_{f}_gain_of_mean"] = g["gain_of_mean"]
        h[f"refine_{f}_max_relative_gain"] = g["max_relative_gain"]
        h[f"refine_{f}_improved_fraction"] = g["improved_fraction"]
        h[f"refine_{f}_candidates_saved"] = v["candidates_saved"]
        h[f"refine_{f}_candidates_saved_factor"] = v["candidates_saved_factor"]
    elif e["kind"] == "optimize":
      for name, v in e["runs"].items():
        h[f"optimize_{name}_gain"] = v["gain"]
        h[f"optimize_{name}_fresh_gain"] = v["fresh_candidates"]["gain"]
    elif e["kind"] == "gradient":
      for f, v in e["fields"].items():
        h[f"gradient_{f}_rel_err"] = v["best_rel_err_same_selection"]
  return h


def _earlier_entries(device: str, dtype: str, rerun: set) -> list:
  """Cases of an earlier result file that this run did not repeat (``--cases`` a subset), kept with
  the date of their run, so that one file holds every case of its dtype."""
  import json
  path = common.result_path(NAME, device, dtype)
  if not path.exists():
    return []
  try:
    doc = json.loads(path.read_text())
  except (OSError, json.JSONDecodeError):
    return []
  keep = []
  for e in doc.get("cases", []):
    if e.get("kind") in rerun or "error" in e:
      continue
    e.setdefault("run_date", doc.get("date"))
    keep.append(e)
  return keep


def main(args) -> list:
  p = common.plan(args, FULL, QUICK, ("candidates", "voxel_size", "opt_steps", "factors",
                                      "iterations", "derivatives"))
  p["seed"] = args.seed
  cases = getattr(args, "cases", None) or ["refine", "optimize", "gradient"]
  started, load0 = common.utc_now(), common.load_average()
  isolate = not (args.quick or args.no_isolate)
  print(f"[design] plan: {p}, cases {cases}", flush=True)
  per_dtype = {}
  for kind in cases:
    dt = "f64" if kind == "gradient" else "f32"
    case = dict(kind=kind, dtype=dt, label=f"design/{kind}", **p)
    per_dtype.setdefault(dt, []).extend(
        common.run_cases(MODULE, [case], x64=(dt == "f64"), isolate=isolate, timeout_s=3600.0))
  everything = [r for rs in per_dtype.values() for r in rs]
  device = common.device_tag(args, everything)
  written = []
  for dt, rs in per_dtype.items():
    entries = [_entry(r) for r in rs]
    entries += _earlier_entries(device, dt, {e["kind"] for e in entries})
    payload = common.header(NAME, args, everything, started, load0)
    payload.update({
        "sizes": p,
        "workload": {"hand": "ftm_jax.hand.model.load_hand('shadow') (C = 0.01 C4/C5, 0.5-100 N)",
                     "under_palm_box_m": UNDER_PALM, "moment_arm_bounds_m": ARM_BOUNDS},
        "cases": entries,
        "headline": _headline(entries),
    })
    path = common.write_result(NAME, device, dt, payload)
    written.append(path)
    print(f"[design] {dt}: wrote {path}", flush=True)
    for k, v in payload["headline"].items():
      print(f"    {k}: {v:.4g}" if isinstance(v, float) else f"    {k}: {v}", flush=True)
    for e in entries:
      if "error" in e:
        print(f"    {e['name']}: ERROR {e['error'][:300]}", flush=True)
  return written


if __name__ == "__main__":  # python -m benchmarks.bench_design [options]
  import argparse
  import sys

  from benchmarks.__main__ import _common_arguments

  parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_design", description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
  _common_arguments(parser)
  add_arguments(parser)
  main(parser.parse_args())
  sys.exit(0)
