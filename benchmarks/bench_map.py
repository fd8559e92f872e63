"""End-to-end map benchmark: whole-hand and single-finger FtM maps of the bundled Shadow Hand.

Cases (each in a fresh subprocess, which also gives its peak memory):

* ``ftm_jax/sample``: ``build_map(hand, fingers, voxel_size, candidates, method="sample")``: quasi-random
  candidates, MJX kinematics of all requested fingers in one pass, exact metrics, per-voxel selection,
  one compiled call. Timed on a second call (compile measured apart); ``run_s`` is the compiled
  program alone, ``wall_s`` the whole ``build_map`` call (grid sizing pass, transfers, arrays).
* ``ftm_jax/ik``: the same with ``method="ik"`` (the paper's way: DLS IK from random seeds to each
  voxel centre).
* ``mujoco+pycapacity``: what a user would do today on the same candidate kind: MuJoCo's C API for the
  kinematics of a hand configuration, then per finger pycapacity's ``hyper_plane_shift_method`` for
  the force zonotope (peak forces along the 9 directions from its H-representation) and
  ``human.acceleration_polytope`` for the DMI radius, JLI in numpy. Timed on a sample of hand
  configurations and scaled linearly to the candidate count of the ftm_jax case (stated in the
  result as ``projected``): per-voxel selection is not included, which favours the baseline.
  ``--no-baselines`` skips it (e.g. on a GPU machine, against the CPU results). Its code:
  :func:`benchmarks.baselines.mujoco_fingertips`, :func:`benchmarks.baselines.pycapacity_metrics`.
* ``stages`` (``--stages``): where the time of a sample map goes. Candidate generation, MJX
  kinematics (tips, Jacobians, mass matrices), metrics (``assess_batch``) and per-voxel selection
  (``voxel_index`` + ``update_state``) of one chunk, each jitted and timed alone, and scaled by the
  number of chunks of the first whole-hand case; separately jitted stages write their intermediates to
  memory, which the fused map program need not, so the sum is an upper estimate.
"""

from __future__ import annotations

import hashlib
import time

import numpy as np

from benchmarks import baselines, bench_profile, common

NAME = "map"
MODULE = "benchmarks.bench_map"

FULL = dict(voxel_size=0.002, candidates=[1 << 22], index_candidates=[1 << 20], ik_seeds=4,
            ik_fingers=["index"], baseline_sample=100, chunk=1 << 14, repeats=2)
QUICK = dict(voxel_size=0.004, candidates=[1 << 13], index_candidates=[], ik_seeds=2,
             ik_fingers=["index"], baseline_sample=5, chunk=1 << 12, repeats=1)


def _ftm_case(case: dict) -> dict:
  import jax
  from ftm_jax.hand.model import load_hand
  from ftm_jax.maps import build_map

  hand = load_hand("shadow")
  fingers = None if case["fingers"] == "all" else case["fingers"]
  kw = dict(voxel_size=case["voxel_size"], candidates=case["candidates"], method=case["method"],
            chunk_size=case["chunk"], key=jax.random.key(case["seed"]),
            prune=case.get("prune", True))
  if case["method"] == "ik":
    kw["ik_iterations"] = case.get("ik_iterations", 20)
  t0 = time.perf_counter()
  first = build_map(hand, fingers, **kw)
  first_wall = time.perf_counter() - t0
  runs = []
  for _ in range(case["repeats"]):
    t = time.perf_counter()
    maps = build_map(hand, fingers, **kw)
    wall = time.perf_counter() - t
    meta = next(iter(maps.values())).metadata
    runs.append({"wall_s": wall, "run_s": meta["run_seconds"]})
  memory = common.memory_snapshot()
  meta0 = next(iter(first.values())).metadata
  per_finger = {}
  digest = hashlib.sha256()
  for name, m in maps.items():
    s = m.summary()
    per_finger[name] = {"reachable_voxels": s["voxels"], "fi": s["fi"], "dmi": s["dmi"],
                        "jli": s["jli"], "ftm": s["ftm"], "grid": list(m.shape),
                        "candidates_in_grid": int(m.counts.sum()),
                        "evaluated_in_full": m.metadata["evaluated_in_full"]}
    for field in (m.q, m.counts, m.fi, m.dmi, m.jli, m.ftm, m.peak_forces, np.float64(m.r_max)):
      digest.update(np.ascontiguousarray(field).tobytes())
  voxels = sum(v["reachable_voxels"] for v in per_finger.values())
  finger_candidates = sum(v["candidates_in_grid"] for v in per_finger.values())
  run = sorted(r["run_s"] for r in runs)
  wall = sorted(r["wall_s"] for r in runs)
  evaluated = int(meta0["evaluated"]) * len(maps)
  return {
      "fingers": list(maps), "per_finger": per_finger, "reachable_voxels": voxels,
      "finger_candidates_evaluated": evaluated,
      "candidates_per_reachable_voxel": finger_candidates / max(voxels, 1),
      "compile_s": meta0["compile_seconds"], "first_call_wall_s": first_wall,
      "run_s": {"min": run[0], "median": float(np.median(run)), "max": run[-1], "all": run},
      "wall_s": {"min": wall[0], "median": float(np.median(wall)), "max": wall[-1], "all": wall},
      "throughput_finger_candidates_per_s": evaluated / float(np.median(run)),
      "dtype": meta0["dtype"], "_memory": memory, "pruned": meta0["pruned"],
      "evaluated_in_full": sum(v["evaluated_in_full"] for v in per_finger.values()),
      "map_sha256": digest.hexdigest(),
  }


def _baseline_case(case: dict) -> dict:
  import mujoco  # noqa: F401  (imported before timing)
  from pycapacity import algorithms, human  # noqa: F401
  from ftm_jax.hand.model import load_hand

  hand = load_hand("shadow")
  rng = np.random.default_rng(case["seed"])
  fingers = list(hand.fingers)
  specs = {f: baselines.numpy_spec(hand.fingers[f].spec) for f in fingers}
  n = case["n"]
  qs = {f: rng.uniform(hand.fingers[f].q_min, hand.fingers[f].q_max,
                       (n, hand.fingers[f].num_joints)) for f in fingers}
  t0 = time.perf_counter()
  kin = baselines.mujoco_fingertips(hand, qs, fingers)
  for k in range(n):
    for f in fingers:
      baselines.pycapacity_metrics(specs[f], kin[f]["jac"][k], kin[f]["mass"][k], qs[f][k])
  elapsed = time.perf_counter() - t0
  return {"hand_configs_timed": n, "finger_candidates_timed": n * len(fingers),
          "seconds": elapsed, "seconds_per_finger_candidate": elapsed / (n * len(fingers)),
          "_memory": common.memory_snapshot()}


def _stages_case(case: dict) -> dict:
  import jax
  from ftm_jax.hand.kinematics import chain_kinematics
  from ftm_jax.hand.model import load_hand
  from ftm_jax.maps import build as mb
  from ftm_jax.maps import candidates as cand
  from ftm_jax.maps import selection
  from ftm_jax.maps.grid import make_grid
  from ftm_jax.metrics import composite
  from ftm_jax.metrics.spec import merge_parallel_tendons

  hand = load_hand("shadow")
  names = mb.resolve_fingers(hand, None if case["fingers"] == "all" else case["fingers"])
  frame, chains = hand.frame, hand.chains(names)
  k_bounds, k_run = jax.random.split(jax.random.key(case["seed"]))
  bounds = mb.workspace_bounds(hand, names, samples=1 << 16, key=k_bounds)
  grids = tuple(make_grid(*bounds[n], case["voxel_size"]) for n in names)
  # as build_map evaluates them: parallel tendon columns merged
  specs = tuple(merge_parallel_tendons(hand.finger(n).spec) for n in names)
  mx = hand.mjx_model
  dtype = mx.body_pos.dtype
  chunk = case["chunk"]

  @jax.jit
  def gen(specs, key):
    return tuple(cand.sample_configurations(key, chunk, chunk, chains, specs, dtype))

  @jax.jit
  def kin(mx, qs):
    out = jax.vmap(lambda *q: chain_kinematics(mx, frame, chains, q, mass=True))(*qs)
    return tuple((k.tip, k.jac, k.mass) for k in out)

  @jax.jit
  def metrics(specs, qs, kins):
    return tuple(composite.assess_batch(s, jac, mass, q)
                 for s, q, (_, jac, mass) in zip(specs, qs, kins))

  select = jax.jit(bench_profile.select_function(grids))

  states = tuple(selection.init_state(g.size, c.num_joints, np.shape(s.directions)[0], dtype)
                 for g, c, s in zip(grids, chains, specs))
  rep = dict(repeats=case["repeats"], min_repeats=3, max_seconds=5.0)
  t_gen = common.time_call(lambda: gen(specs, k_run), **rep)
  qs = t_gen.pop("result")
  t_kin = common.time_call(lambda: kin(mx, qs), **rep)
  kins = t_kin.pop("result")
  t_met = common.time_call(lambda: metrics(specs, qs, kins), **rep)
  assessed = t_met.pop("result")
  t_sel = common.time_call(lambda: select(states, qs, kins, assessed), **rep)
  t_sel.pop("result")
  memory = common.memory_snapshot()
  n_chunks = -(-case["candidates"] // chunk)
  stages = {}
  for label, t in (("candidates", t_gen), ("kinematics", t_kin), ("metrics", t_met),
                   ("selection", t_sel)):
    stages[label] = {"per_chunk_median_s": t["median_s"], "per_chunk_min_s": t["min_s"],
                     "compile_s": t["compile_s"], "scaled_to_candidates_s": t["median_s"] * n_chunks}
  total = sum(v["scaled_to_candidates_s"] for v in stages.values())
  for v in stages.values():
    v["share"] = v["scaled_to_candidates_s"] / total if total > 0 else None
  return {"fingers": list(names), "chunk": chunk, "candidates": case["candidates"],
          "n_chunks": n_chunks, "grid_voxels": {n: g.size for n, g in zip(names, grids)},
          "stages": stages, "sum_scaled_s": total,
          "note": "each stage jitted and timed alone on one chunk of whole-hand candidates, times "
                  "the number of chunks; intermediates go through memory between stages",
          "_memory": memory}


def run_case(case: dict) -> dict:
  return common.dispatch(case, {"ftm_jax": _ftm_case, "baseline": _baseline_case,
                                "stages": _stages_case})


def add_arguments(p) -> None:
  p.add_argument("--candidates", type=int, nargs="*", help="whole-hand sample candidates")
  p.add_argument("--index-candidates", type=int, nargs="*", help="index-finger sample candidates")
  p.add_argument("--ik-seeds", type=int, help="IK seeds per voxel (0: no IK case)")
  p.add_argument("--ik-fingers", nargs="*", help="fingers of the IK case ('all' for every one)")
  p.add_argument("--voxel-size", type=float)
  p.add_argument("--baseline-sample", type=int)
  p.add_argument("--chunk", type=int, nargs="+",
                 help="candidates per chunk; several values sweep the whole-hand sample cases "
                      "(the other cases use the first)")
  p.add_argument("--no-baselines", action="store_true", help="skip the mujoco+pycapacity baseline")
  p.add_argument("--no-full", action="store_true",
                 help="skip the whole-hand map evaluated in full (no pruning), the pruned map's check")
  p.add_argument("--stages", action="store_true",
                 help="also time the stages of the first whole-hand case one chunk at a time")


def main(args) -> list:
  p = common.plan(args, FULL, QUICK, ("candidates", "index_candidates", "ik_seeds", "ik_fingers",
                                      "voxel_size", "baseline_sample", "chunk", "repeats"))
  started, load0 = common.utc_now(), common.load_average()
  chunks = p["chunk"] if isinstance(p["chunk"], list) else [p["chunk"]]
  p["chunk"] = chunks
  base = dict(voxel_size=p["voxel_size"], chunk=chunks[0], repeats=p["repeats"], seed=args.seed)
  sweep = lambda c: "" if len(chunks) == 1 else f" chunk={c}"
  cases = [dict(kind="ftm_jax", fingers="all", method="sample", candidates=n,
                label=f"whole hand sample n={n}{sweep(c)}", **dict(base, chunk=c))
           for n in p["candidates"] for c in chunks]
  if p["candidates"] and not getattr(args, "no_full", False):  # the same map, evaluated in full
    cases.append(dict(kind="ftm_jax", fingers="all", method="sample", candidates=p["candidates"][-1],
                      prune=False, label=f"whole hand sample n={p['candidates'][-1]} full",
                      **base))
  cases += [dict(kind="ftm_jax", fingers=["index"], method="sample", candidates=n,
                 label=f"index sample n={n}", **base) for n in p["index_candidates"]]
  if p["ik_seeds"]:
    fl = "all" if p["ik_fingers"] == ["all"] else p["ik_fingers"]
    cases.append(dict(kind="ftm_jax", fingers=fl, method="ik", candidates=p["ik_seeds"],
                      label=f"{fl} ik seeds={p['ik_seeds']}", **base))
  if getattr(args, "stages", False):
    cases.append(dict(kind="stages", fingers="all", candidates=(p["candidates"] or [1 << 22])[0],
                      label="whole hand stages", **base))
  results = common.run_cases(MODULE, cases, x64=False, isolate=not args.quick, timeout_s=3000)
  stage_results = [r for r in results if r["case"]["kind"] == "stages"]
  results = [r for r in results if r["case"]["kind"] != "stages"]
  if getattr(args, "no_baselines", False):
    baseline = [{"case": {"kind": "baseline"}, "error": "skipped (--no-baselines)"}]
  else:
    baseline = common.run_cases(MODULE, [dict(kind="baseline", n=p["baseline_sample"],
                                               seed=args.seed, label="mujoco+pycapacity")],
                                x64=True, isolate=True)
  everything = results + baseline + stage_results
  device = common.device_tag(args, everything)
  b = baseline[0]
  entries = []
  for r in results:
    e = {"name": f"ftm_jax/{r['case']['method']}", "label": r["case"]["label"], **r}
    if "error" not in r and "error" not in b:
      projected = b["seconds_per_finger_candidate"] * r["finger_candidates_evaluated"]
      e["baseline_projected_s"] = projected
      e["speedup_vs_mujoco_pycapacity"] = projected / r["run_s"]["median"]
    if "error" not in r:
      e["peak_memory_bytes"] = common.peak_memory_bytes(r)
    entries.append(e)
  payload = common.header(NAME, args, everything, started, load0)
  payload.update({
      "sizes": p,
      "cases": entries,
      "baseline": {"name": "mujoco+pycapacity", **b,
                   "note": "timed on a sample of hand configurations and scaled linearly to each "
                           "case's evaluated finger candidates; no per-voxel selection"},
      "goal": "whole-hand 2 mm map under 10 s on the 2-core CPU after compilation, under 0.5 s "
              "on an H100, at least 1000x the pycapacity pipeline",
  })
  if stage_results:
    payload["stages"] = stage_results
  checks = []
  for e in entries:
    if "error" in e or e["case"].get("fingers") != "all" or e["case"].get("method") != "sample":
      continue
    limit = 0.5 if payload.get("jax_backend") == "gpu" else 10.0
    checks.append({"label": e["label"], "run_s_median": e["run_s"]["median"], "limit_s": limit,
                   "candidates_per_reachable_voxel": e["candidates_per_reachable_voxel"],
                   "met": e["run_s"]["median"] < limit and
                          e["candidates_per_reachable_voxel"] >= 64,
                   "ratio_to_limit": e["run_s"]["median"] / limit})
  if checks:
    payload["goal_check"] = checks
  full = [e for e in entries if e["case"].get("prune") is False and "error" not in e]
  for f in full:
    same = [e for e in entries if "error" not in e and e is not f and e["case"]["method"] == "sample"
            and e["case"]["fingers"] == "all" and e["case"]["candidates"] == f["case"]["candidates"]
            and e["case"]["chunk"] == f["case"]["chunk"]]
    for e in same:
      payload.setdefault("pruning_check", []).append({
          "label": e["label"], "full_label": f["label"],
          "identical_map": e["map_sha256"] == f["map_sha256"],
          "run_s_pruned": e["run_s"]["median"], "run_s_full": f["run_s"]["median"],
          "speedup": f["run_s"]["median"] / e["run_s"]["median"],
          "compile_s_pruned": e["compile_s"], "compile_s_full": f["compile_s"],
          "fraction_evaluated_in_full": e["evaluated_in_full"] / e["finger_candidates_evaluated"]})
  path = common.write_result(NAME, device, "f32", payload)
  for e in entries:
    if "error" in e:
      print(f"  {e['label']}: ERROR {e['error'][:300]}")
      continue
    print(f"  {e['label']}: run {e['run_s']['median']:.3f} s, wall {e['wall_s']['median']:.3f} s, "
          f"compile {e['compile_s']:.1f} s, voxels {e['reachable_voxels']}, "
          f"{e['candidates_per_reachable_voxel']:.1f} cand/voxel, "
          f"x{e.get('speedup_vs_mujoco_pycapacity', float('nan')):.0f} vs baseline, "
          f"peak {(e.get('peak_memory_bytes') or 0) / 2**20:.0f} MiB")
  for c in payload.get("pruning_check", []):
    print(f"  pruning: {c['label']} vs {c['full_label']}: identical map {c['identical_map']}, "
          f"x{c['speedup']:.2f}, {100 * c['fraction_evaluated_in_full']:.1f}% evaluated in full")
  for r in stage_results:
    if "error" in r:
      print(f"  stages: ERROR {r['error'][:300]}")
      continue
    print("  stages (scaled): " + ", ".join(
        f"{k} {v['scaled_to_candidates_s']:.3f} s ({100 * (v['share'] or 0):.0f}%)"
        for k, v in r["stages"].items()))
  return [path]
