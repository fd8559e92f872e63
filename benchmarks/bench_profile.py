"""Per-stage profile of a whole-hand map: candidates, kinematics, each finger's FI, R(P_acc) and JLI, and
the per-voxel selection, each jitted and timed alone on one chunk.

The bundled Shadow Hand, every finger (the specs as ``build_map`` evaluates them: parallel tendon
columns merged, :func:`ftm_jax.metrics.spec.merge_parallel_tendons`), one chunk of ``--chunk`` quasi-random whole-hand
configurations (key ``--seed``), paper voxel 2 mm. Stages (each its own compiled program; its
inputs made beforehand and kept in memory, so each time is of that stage alone):

* ``candidates``: the chunk's configurations (Halton points scaled to the joint limits);
* ``kinematics``: the whole hand's tips, Jacobians and mass matrices as the map computes them
  (:mod:`ftm_jax.hand.rigid`, vmapped); ``kinematics, MJX pass``: the same from MJX's vmapped
  whole-model pass (the earlier path, for comparison in the same run; not in the pipeline);
* ``<finger> bounds``: what the map's exact pruning computes for every candidate (the prepared
  zonotopes and the upper bounds of FI, R and the score from the default 10 + 4 generator pairs;
  not in the pipeline, which evaluates every candidate in full);
* ``<finger> FI``: the peak forces along the finger's directions and their weighted mean (eq. 17);
* ``<finger> R(P_acc)``: the acceleration radius (eq. 20);
* ``<finger> JLI``: the joint-limit index (eq. 23);
* ``<finger> metrics``: the three together as the map builder runs them (one fused program,
  ``ftm_jax.metrics.composite.assess_batch``): compared with the sum of the three above;
* ``<finger> metrics, every tendon``: the same without merging parallel tendon columns
  (``build_map(..., merge_tendons=False)``), for comparison;
* ``<finger> trailing metrics`` and ``..., unpadded``: FI, R and JLI as above in one program, at
  the padded width and at the chunk's own size, where the map pads the chunk
  (:func:`ftm_jax.geometry.linalg.unaliased`: rows of the trailing layout 4 KiB apart);
  ``unpadded_cost_per_config_ratio`` is the unpadded time per configuration over the padded one's;
* ``selection``: the per-voxel best-candidate update of every finger's grid.

Each stage records its time per chunk (median of ``--repeats``), its throughput (configurations per
second), the time scaled to ``--candidates`` (times the number of chunks) and its share of the sum,
and XLA's cost analysis of its compiled program (FLOPs, bytes accessed), from which the achieved
FLOP/s and bytes/s follow. On a GPU whose peak is known (``PEAKS``: NVIDIA's data sheets), the
fractions of the peak reached are stated.
"""

from __future__ import annotations

import numpy as np

from benchmarks import common

NAME = "profile"
MODULE = "benchmarks.bench_profile"

FULL = dict(voxel_size=0.002, chunk=1 << 14, candidates=1 << 22, repeats=5, max_seconds=5.0)
QUICK = dict(voxel_size=0.004, chunk=1 << 10, candidates=1 << 12, repeats=2, max_seconds=1.0)

#: Dense fp32 (non-tensor-core) FLOP/s and memory bandwidth (bytes/s) of known devices, from
#: NVIDIA's H100 and H200 data sheets (SXM parts).
PEAKS = {"NVIDIA H100 80GB HBM3": {"flops_per_s": 67e12, "bytes_per_s": 3.35e12},
         "NVIDIA H200": {"flops_per_s": 67e12, "bytes_per_s": 4.8e12}}


def _cost(compiled) -> dict:
  """FLOPs and bytes accessed of a compiled program, from XLA's cost analysis (None if absent)."""
  try:
    ca = compiled.cost_analysis()
  except Exception:  # noqa: BLE001 - a backend without cost analysis
    return {"flops": None, "bytes_accessed": None}
  if isinstance(ca, (list, tuple)):
    ca = ca[0] if ca else {}
  ca = ca or {}
  return {"flops": ca.get("flops"), "bytes_accessed": ca.get("bytes accessed")}


def select_function(grids):
  """The per-voxel selection stage of every finger's grid, as a function of (states, qs, kins,
  assessed): what the map builder does with each chunk's candidates (also bench_map's stages)."""
  from ftm_jax.maps import selection
  from ftm_jax.maps.grid import voxel_index

  def select(states, qs, kins, assessed):
    out = []
    for st, g, q, (tip, _, _), a in zip(states, grids, qs, kins, assessed):
      flat, inside = voxel_index(tip, g.origin, g.voxel_size, g.shape)
      out.append(selection.update_state(st, flat, inside, q, a))
    return tuple(out)
  return select


def _profile_case(case: dict) -> dict:
  import jax
  import jax.numpy as jnp
  from ftm_jax.geometry import linalg
  from ftm_jax.hand import kinematics, mjx_import
  from ftm_jax.hand.chain import assemble_qpos
  from ftm_jax.hand.model import load_hand
  from ftm_jax.maps import build as mb
  from ftm_jax.maps import candidates as cand
  from ftm_jax.maps import selection
  from ftm_jax.maps.grid import make_grid
  from ftm_jax.maps import pruning
  from ftm_jax.metrics import bounds as pb
  from ftm_jax.metrics import composite, force, front, joint_limits
  from ftm_jax.metrics.spec import merge_parallel_tendons

  hand = load_hand("shadow")
  names = mb.resolve_fingers(hand, None)
  frame, chains = hand.frame, hand.chains(names)
  k_bounds, k_run = jax.random.split(jax.random.key(case["seed"]))
  bounds = mb.workspace_bounds(hand, names, samples=1 << 16, key=k_bounds)
  grids = tuple(make_grid(*bounds[n], case["voxel_size"]) for n in names)
  full_specs = tuple(hand.finger(n).spec for n in names)
  specs = tuple(merge_parallel_tendons(s) for s in full_specs)
  mx = hand.mjx_model
  dtype = mx.body_pos.dtype
  chunk = case["chunk"]
  width = linalg.unaliased(chunk)  # what the map computes per chunk (padded where rows alias)
  rep = dict(repeats=case["repeats"], min_repeats=3, max_seconds=case["max_seconds"])
  stages = {}

  def timed(label, fn, *args, finger=None):
    jitted = jax.jit(fn)
    compiled = jitted.lower(*args).compile()
    t = common.time_call(lambda: compiled(*args), **rep)
    out = t.pop("result")
    c = _cost(compiled)
    s = {"finger": finger, "per_chunk_median_s": t["median_s"], "per_chunk_min_s": t["min_s"],
         "times_s": t["times_s"], "configs_per_s": width / t["median_s"], **c}
    for k, per in (("flops", "flops_per_s"), ("bytes_accessed", "bytes_per_s")):
      s[per] = c[k] / t["median_s"] if c[k] else None
    stages[label] = s
    return out

  qs = timed("candidates", lambda sp, key: tuple(
      cand.sample_configurations(key, chunk, width, chains, sp, dtype)), specs, k_run)

  def kin(mx, qs):  # the map's path (ftm_jax.hand.rigid)
    out = cand.kinematics_batch(mx, frame, chains, qs, gravity=False)
    return tuple((k.tip, k.jac, k.mass) for k in out)

  def kin_mjx(mx, qs):  # the same from MJX's whole-model pass, vmapped (the earlier path)
    def one(*q):
      mjx = mjx_import.mjx()
      qpos = assemble_qpos(frame, chains, q, dtype)
      d = mjx.com_pos(mx, mjx.kinematics(mx, mjx.make_data(mx).replace(qpos=qpos)))
      return tuple((t.tip, t.jac, t.mass) for t in kinematics.mjx_chain_terms(mx, d, chains, True,
                                                                         False))
    return jax.vmap(one)(*qs)

  kins = timed("kinematics", kin, mx, qs)
  timed("kinematics, MJX pass", kin_mjx, mx, qs)
  assessed = []
  move = lambda x: jnp.moveaxis(x, 0, -1)
  for n, spec, full, q, (_, jac, mass) in zip(names, specs, full_specs, qs, kins):
    jt, mt, qt = move(jac), move(mass), move(q)
    c = jnp.asarray(spec.coupling, dtype)
    d = jnp.asarray(spec.directions, dtype)

    def fi(spec, jt, c, d):
      z, _ = front.peak_forces_trailing(jt, c, spec.f_min, spec.f_max, d,
                                        constraints=spec.constraints)
      return force.weighted_mean(z, spec.weights)

    def radius(spec, jt, mt, c):
      return front.acceleration_radius_trailing(jt, mt, c, spec.f_min, spec.f_max,
                                                constraints=spec.constraints)

    def jli(spec, qt):
      return linalg.prod_leading(joint_limits.joint_penalty(qt, spec.q_min, spec.q_max))

    def upper(spec, jt, mt, qt):  # what the pruning computes for every candidate
      prep = pb.prepare(spec, jt, mt)
      table = pb.pairs(spec.num_tendons)
      settings = pruning.PruneSettings()
      fi_ub, r_ub = pb.upper_bounds(prep, spec.weights, table[:settings.force_pairs],
                                    table[:settings.acc_pairs])
      return fi_ub * r_ub * joint_limits.joint_limit_index_batched(qt, spec.q_min, spec.q_max)

    timed(f"{n} bounds", upper, spec, jt, mt, qt, finger=n)
    timed(f"{n} FI", fi, spec, jt, c, d, finger=n)
    timed(f"{n} R(P_acc)", radius, spec, jt, mt, c, finger=n)
    timed(f"{n} JLI", jli, spec, qt, finger=n)
    assessed.append(timed(f"{n} metrics", lambda spec, jac, mass, q: composite.assess_batch(
        spec, jac, mass, q), spec, jac, mass, q, finger=n))
    timed(f"{n} metrics, every tendon", lambda spec, jac, mass, q: composite.assess_batch(
        spec, jac, mass, q), full, jac, mass, q, finger=n)
    if width != chunk:  # the same metrics at the unpadded size: trailing rows 4 KiB apart
      def trailing(spec, jt, mt, qt):
        return fi(spec, jt, c, d), radius(spec, jt, mt, c), jli(spec, qt)
      timed(f"{n} trailing metrics", trailing, spec, jt, mt, qt, finger=n)
      timed(f"{n} trailing metrics, unpadded", trailing, spec, jt[..., :chunk], mt[..., :chunk],
            qt[..., :chunk], finger=n)

  states = tuple(selection.init_state(g.size, ch.num_joints, np.shape(s.directions)[0], dtype)
                 for g, ch, s in zip(grids, chains, specs))

  timed("selection", select_function(grids), states, qs, kins, tuple(assessed))
  memory = common.memory_snapshot()
  n_chunks = -(-case["candidates"] // chunk)
  parts = [k for k in stages if "metrics" not in k and "bounds" not in k
           and k != "kinematics, MJX pass"]
  pipeline = ["candidates", "kinematics", "selection"] + [f"{n} metrics" for n in names]
  for v in stages.values():
    v["scaled_to_candidates_s"] = v["per_chunk_median_s"] * n_chunks
  total = sum(stages[k]["scaled_to_candidates_s"] for k in pipeline)
  for k in pipeline:
    stages[k]["share_of_pipeline"] = stages[k]["scaled_to_candidates_s"] / total
  fused = {n: {"fused_s": stages[f"{n} metrics"]["per_chunk_median_s"],
               "sum_of_parts_s": sum(stages[f"{n} {p}"]["per_chunk_median_s"]
                                     for p in ("FI", "R(P_acc)", "JLI")),
               "every_tendon_s": stages[f"{n} metrics, every tendon"]["per_chunk_median_s"],
               "tendons": specs[i].num_tendons, "tendons_unmerged": full_specs[i].num_tendons}
           for i, n in enumerate(names)}
  device = jax.devices()[0]
  peak = PEAKS.get(device.device_kind)
  if peak:
    for v in stages.values():
      for k in ("flops", "bytes"):
        got = v.get(f"{k}_per_s")
        v[f"fraction_of_peak_{k}_per_s"] = got / peak[f"{k}_per_s"] if got else None
  unpadded = {n: stages[f"{n} trailing metrics, unpadded"]["per_chunk_median_s"] / chunk
              / (stages[f"{n} trailing metrics"]["per_chunk_median_s"] / width)
              for n in names if f"{n} trailing metrics" in stages}
  return {"fingers": list(names), "chunk": chunk, "width": width,
          "candidates": case["candidates"], "unpadded_cost_per_config_ratio": unpadded,
          "n_chunks": n_chunks, "grid_voxels": {n: g.size for n, g in zip(names, grids)},
          "stages": stages, "timed_stages": parts, "pipeline": pipeline,
          "pipeline_scaled_s": total, "fused_vs_parts": fused, "device_peak": peak,
          "device_kind": device.device_kind,
          "merge_speedup_metrics": sum(v["every_tendon_s"] for v in fused.values())
                                   / sum(v["fused_s"] for v in fused.values()),
          "_memory": memory}


def run_case(case: dict) -> dict:
  return common.dispatch(case, {"profile": _profile_case})


def add_arguments(p) -> None:
  p.add_argument("--chunk", type=int, default=None, help="configurations per chunk (2^14)")
  p.add_argument("--candidates", type=int, default=None,
                 help="whole-hand candidates the per-chunk times are scaled to (2^22)")
  p.add_argument("--voxel-size", dest="voxel_size", type=float, default=None, help="m (0.002)")


def main(args) -> list:
  p = common.plan(args, FULL, QUICK, ("voxel_size", "chunk", "candidates", "repeats",
                                      "max_seconds"))
  p["seed"] = args.seed
  started, load0 = common.utc_now(), common.load_average()
  print(f"[profile] plan: {p}", flush=True)
  results = common.run_cases(MODULE, [dict(kind="profile", label="whole hand stages", **p)],
                             x64=False, isolate=True, timeout_s=3000)
  device = common.device_tag(args, results)
  r = results[0]
  payload = common.header(NAME, args, results, started, load0)
  payload["sizes"] = p
  payload["workload"] = {"hand": "ftm_jax.hand.model.load_hand('shadow')", "fingers": "all",
                         "items": "one finger configuration (one chunk of whole-hand "
                                  "configurations per stage)"}
  if "error" in r:
    payload["error"] = r["error"]
    path = common.write_result(NAME, device, "f32", payload)
    print(f"[profile] ERROR {r['error'][:400]}")
    return [path]
  payload["profile"] = {k: v for k, v in r.items() if k != "case"}
  # the table's rows: the pipeline's stages (per chunk; the per-metric parts stay in "profile")
  payload["cases"] = [
      {"name": f"ftm_jax/{k} (one chunk)", "n": r["chunk"], "items_unit": "configs",
       "time_s": {"median": v["per_chunk_median_s"], "min": v["per_chunk_min_s"],
                  "all": v["times_s"]},
       "throughput_items_per_s": v["configs_per_s"],
       "peak_memory_bytes": common.peak_memory_bytes(r)}
      for k, v in ((k, r["stages"][k]) for k in r["pipeline"])]
  payload["headline"] = {
      **{f"share_{k}": r["stages"][k]["share_of_pipeline"] for k in r["pipeline"]},
      "pipeline_scaled_s": r["pipeline_scaled_s"],
      "metrics_speedup_from_merged_tendons": r["merge_speedup_metrics"]}
  path = common.write_result(NAME, device, "f32", payload)
  print(f"[profile] wrote {path}")
  for k, v in r["stages"].items():
    fl = f"  {v['flops_per_s'] / 1e9:.3g} GFLOP/s" if v.get("flops_per_s") else ""
    sh = (f"  {100 * v['share_of_pipeline']:.1f}% of the pipeline"
          if "share_of_pipeline" in v else "")
    print(f"    {k:<20} {v['per_chunk_median_s'] * 1e3:9.3f} ms/chunk  "
          f"{v['configs_per_s']:.3g} configs/s{fl}{sh}", flush=True)
  print(f"    pipeline scaled to {p['candidates']} candidates: {r['pipeline_scaled_s']:.2f} s")
  return [path]
