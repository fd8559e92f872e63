"""Whole-hand kinematics benchmark: every finger's tip, Jacobian and mass matrix from one configuration.

The bundled Shadow Hand (``ftm_jax.hand.model.load_hand('shadow')``), all five fingers in one pass.
Configurations are random, fixed by ``--seed``: every finger joint uniform in the inner 98 % of its
range (the other joints stay at qpos0).

Cases (each in a fresh subprocess, which also gives its peak memory):

* ``ftm_jax/mjx``: ``jit(vmap(compiled_kinematics(hand, fingers)))`` over a batch (MJX ``kinematics``,
  ``com_pos``, ``crb``, ``full_m``, ``jac`` per finger), float32 (or float64 with ``--dtype f64``);
* ``mujoco``: MuJoCo's C API from a Python loop, float64: per configuration ``mj_kinematics``,
  ``mj_comPos``, ``mj_crb``, ``mj_fullM``, and per finger the tip point and ``mj_jac``, the results
  rotated into the hand frame and the mass blocks cut out, as ftm_jax returns them.

The MJX case also checks its results against MuJoCo C on the first configurations (``agreement``).
"""

from __future__ import annotations

import numpy as np

from benchmarks import common

NAME = "kinematics"
MODULE = "benchmarks.bench_kinematics"

FULL = dict(sizes=[1_000, 10_000, 100_000], chunked_sizes=[100_000], mujoco_sample=2000, repeats=5,
            max_seconds=10.0)
QUICK = dict(sizes=[64], chunked_sizes=[], mujoco_sample=50, repeats=2, max_seconds=2.0)
AGREEMENT_CONFIGS = 20


def make_configs(hand, n: int, seed: int) -> dict[str, np.ndarray]:
  """Finger name -> (n, m) float64 configurations inside the joint limits."""
  rng = np.random.default_rng(seed)
  out = {}
  for name, f in hand.fingers.items():
    lo, hi = np.asarray(f.q_min, np.float64), np.asarray(f.q_max, np.float64)
    out[name] = lo + (hi - lo) * rng.uniform(0.01, 0.99, (n, f.num_joints))
  return out


def mujoco_kinematics(hand, qs: dict[str, np.ndarray], count: int | None = None) -> dict:
  """MuJoCo C API in a Python loop: per finger (n, 3) tips, (n, 3, m) Jacobians, (n, m, m) masses."""
  import mujoco

  m = hand.mj_model
  d = mujoco.MjData(m)
  rot, org = np.asarray(hand.frame_rotation), np.asarray(hand.frame_origin)
  n = len(next(iter(qs.values()))) if count is None else count
  info = [(name, np.asarray(f.qpos_adr), np.asarray(f.dof_adr), int(f.tip_body),
           np.asarray(f.tip_offset, np.float64)) for name, f in hand.fingers.items()]
  out = {name: {"tip": np.empty((n, 3)), "jac": np.empty((n, 3, len(dof))),
                "mass": np.empty((n, len(dof), len(dof)))} for name, _, dof, _, _ in info}
  full = np.zeros((m.nv, m.nv))
  jacp = np.zeros((3, m.nv))
  qpos0 = np.asarray(hand.qpos0, np.float64)
  ix = {name: np.ix_(dof, dof) for name, _, dof, _, _ in info}
  for k in range(n):
    d.qpos[:] = qpos0
    for name, qadr, _, _, _ in info:
      d.qpos[qadr] = qs[name][k]
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    mujoco.mj_crb(m, d)
    mujoco.mj_fullM(m, d, full)
    for name, _, dof, body, offset in info:
      x = d.xpos[body] + d.xmat[body].reshape(3, 3) @ offset
      mujoco.mj_jac(m, d, jacp, None, x, body)
      o = out[name]
      o["tip"][k] = rot.T @ (x - org)
      o["jac"][k] = rot.T @ jacp[:, dof]
      o["mass"][k] = full[ix[name]]
  return out


def _mjx_case(case: dict) -> dict:
  import jax
  import jax.numpy as jnp
  from ftm_jax.hand.kinematics import compiled_kinematics
  from ftm_jax.hand.model import load_hand

  dtype = case["dtype"]
  if (dtype == "f64") != bool(jax.config.jax_enable_x64):
    raise RuntimeError(f"dtype {dtype} needs JAX_ENABLE_X64={'1' if dtype == 'f64' else '0'}")
  hand = load_hand("shadow")
  names = tuple(hand.fingers)
  mx = hand.mjx_model
  fdt = mx.body_pos.dtype
  n = case["n"]
  qs_np = make_configs(hand, n, case["seed"])
  qs = tuple(jax.device_put(jnp.asarray(qs_np[f], fdt)) for f in names)
  jax.block_until_ready(qs)
  fn = compiled_kinematics(hand, names)
  if case.get("chunk"):  # vmapped chunks under lax.map
    chunk = case["chunk"]
    batched = jax.jit(lambda m, q: jax.lax.map(lambda x: fn(m, x), q, batch_size=chunk))
  else:
    batched = jax.jit(jax.vmap(fn, in_axes=(None, 0)))
  timing = common.time_call(lambda: batched(mx, qs), repeats=case["repeats"],
                            min_repeats=case["min_repeats"], max_seconds=case["max_seconds"])
  memory = common.memory_snapshot()
  out = timing.pop("result")
  res = common.summarize(timing, n)
  res["model_dtype"] = str(fdt)
  res["fingers"] = list(names)
  res["nq"], res["nv"], res["nbody"] = int(hand.mj_model.nq), int(hand.mj_model.nv), int(
      hand.mj_model.nbody)
  # agreement with MuJoCo C on the first configurations (not timed)
  k = min(AGREEMENT_CONFIGS, n)
  ref = mujoco_kinematics(hand, {f: qs_np[f][:k] for f in names})
  worst = {}
  for f, kin in zip(names, out):
    for field in ("tip", "jac", "mass"):
      a = np.asarray(getattr(kin, field)[:k], np.float64).reshape(k, -1)
      b = ref[f][field].reshape(k, -1)
      err = float(np.max(np.abs(a - b).max(axis=1) / np.abs(b).max(axis=1)))
      worst[field] = max(worst.get(field, 0.0), err)
  res["agreement"] = {"configs": k, **{f"{key}_max_rel_err": v for key, v in worst.items()},
                      "note": "per configuration max|mjx - mujoco| / max|mujoco|, worst finger"}
  res["_memory"] = memory
  return res


def _mujoco_case(case: dict) -> dict:
  import mujoco  # noqa: F401  (imported before timing)
  from ftm_jax.hand.model import load_hand

  hand = load_hand("shadow")
  n = case["n"]
  qs = make_configs(hand, n, case["seed"])
  timing = common.time_call(lambda: mujoco_kinematics(hand, qs), repeats=case["repeats"],
                            min_repeats=case["min_repeats"], max_seconds=case["max_seconds"])
  memory = common.memory_snapshot()
  timing.pop("result")
  res = common.summarize(timing, n)
  res["model_dtype"] = "float64"
  res["calls_per_item"] = ("mj_kinematics, mj_comPos, mj_crb, mj_fullM, "
                           f"{len(hand.fingers)} x mj_jac")
  res["_memory"] = memory
  return res


def run_case(case: dict) -> dict:
  if case["kind"] == "ftm_jax":
    return _mjx_case(case)
  if case["kind"] == "mujoco":
    return _mujoco_case(case)
  raise ValueError(f"unknown case kind {case['kind']!r}")


# ----------------------------------------------------------------------------------- orchestration

def add_arguments(p) -> None:
  p.add_argument("--sizes", type=int, nargs="*", help="batch sizes of the whole-batch MJX cases")
  p.add_argument("--chunked-sizes", type=int, nargs="*",
                 help="batch sizes of the chunked MJX cases (lax.map over vmapped chunks)")
  p.add_argument("--chunk", type=int, default=1000, help="configurations per chunk")
  p.add_argument("--mujoco-sample", type=int, help="configurations timed with MuJoCo C")
  p.add_argument("--dtype", choices=("f32", "f64", "both"), default="f32")
  p.add_argument("--no-baselines", action="store_true", help="skip the MuJoCo C loop")


def case_name(c: dict) -> str:
  if c["kind"] == "ftm_jax":
    return "ftm_jax/mjx-chunked" if c.get("chunk") else "ftm_jax/mjx"
  return "mujoco"


DESCRIPTIONS = {
    "ftm_jax/mjx": "jit(vmap(ftm_jax.hand.kinematics.compiled_kinematics(hand, all 5 fingers))): "
                   "tips, 3xm Jacobians, mxm mass blocks, hand frame",
    "ftm_jax/mjx-chunked": "the same on chunks of --chunk configurations under "
                           "lax.map(batch_size=chunk)",
    "mujoco": "MuJoCo C API from a Python loop: mj_kinematics, mj_comPos, mj_crb, mj_fullM, mj_jac "
              "per finger tip (float64)",
}


def _entry(r: dict) -> dict:
  c = r["case"]
  name = case_name(c)
  e = {"name": name, "label": c.get("label"), "description": DESCRIPTIONS[name], "n": c["n"]}
  if c.get("chunk"):
    e["chunk"] = c["chunk"]
  if "error" in r:
    e["error"] = r["error"]
    return e
  for k in ("items", "repeats", "time_s", "first_call_s", "compile_s", "throughput_items_per_s",
            "throughput_best_items_per_s", "time_per_item_s", "model_dtype", "agreement",
            "calls_per_item", "fingers", "nq", "nv",
            "nbody", "rss_before_case_bytes", "memory", "load_average", "wait_for_idle", "worker_wall_s"):
    if k in r:
      e[k] = r[k]
  mem = r.get("memory", {})
  e["peak_memory_bytes"] = mem.get("device_peak_bytes") or mem.get("host_peak_rss_bytes")
  e["peak_memory_kind"] = ("device peak_bytes_in_use" if mem.get("device_peak_bytes")
                           else "host peak RSS of the case's process")
  e["items_unit"] = "hand configurations (5 fingers each)"
  return e


def main(args) -> list:
  p = dict(QUICK if args.quick else FULL)
  for key in ("sizes", "chunked_sizes", "mujoco_sample", "repeats", "max_seconds"):
    val = getattr(args, key, None)
    if val is not None:
      p[key] = val
  p["seed"] = args.seed
  p["chunk"] = args.chunk
  dtypes = ["f32", "f64"] if args.dtype == "both" else [args.dtype]
  started, load0 = common.utc_now(), common.load_average()
  isolate = not (args.quick or args.no_isolate)
  print(f"[kinematics] plan: {p}, dtypes {dtypes}", flush=True)
  rep = dict(repeats=p["repeats"], min_repeats=min(3, p["repeats"]), max_seconds=p["max_seconds"],
             seed=p["seed"])
  baselines = []
  if not args.no_baselines:
    baselines = common.run_cases(MODULE, [dict(kind="mujoco", n=p["mujoco_sample"], label="mujoco",
                                               **rep)], x64=True, isolate=isolate)
  per_dtype = {}
  for dt in dtypes:
    cases = [dict(kind="ftm_jax", n=n, dtype=dt, label=f"ftm_jax/mjx n={n}", **rep)
             for n in p["sizes"]]
    cases += [dict(kind="ftm_jax", n=n, dtype=dt, chunk=p["chunk"],
                   label=f"ftm_jax/mjx-chunked n={n}", **rep) for n in p["chunked_sizes"]]
    per_dtype[dt] = common.run_cases(MODULE, cases, x64=(dt == "f64"), isolate=isolate)
  everything = baselines + [r for rs in per_dtype.values() for r in rs]
  device = common.device_tag(args, everything)
  base_entries = [_entry(r) for r in baselines]
  written = []
  for dt, rs in per_dtype.items():
    entries = [_entry(r) for r in rs]
    comps, headline = [], {}
    for e in entries:
      for b in base_entries:
        if e.get("throughput_items_per_s") and b.get("throughput_items_per_s"):
          comps.append(common.compare(e, b))
    ok = [e for e in entries if e.get("throughput_items_per_s")]
    if ok:
      best = max(ok, key=lambda e: e["throughput_items_per_s"])
      headline = {"ftm_jax_case": f"{best['name']} n={best['n']}",
                  "ftm_jax_hand_configs_per_s": best["throughput_items_per_s"]}
      for b in base_entries:
        if b.get("throughput_items_per_s"):
          headline["mujoco_hand_configs_per_s"] = b["throughput_items_per_s"]
          c = common.compare(best, b)
          headline["speedup_vs_mujoco"] = c["ratio"]
          headline["speedup_vs_mujoco_best_times"] = c.get("ratio_best")
    payload = common.header(NAME, args, everything, started, load0)
    payload.update({
        "sizes": p,
        "workload": {"hand": "ftm_jax.hand.model.load_hand('shadow')",
                     "items": "one hand configuration = all 5 fingers' tip (3), Jacobian (3xm) and "
                              "mass block (mxm) in the hand frame",
                     "configs": "every finger joint ~ U(inner 98% of its range), others at qpos0"},
        "baselines_dtype": "f64 (MuJoCo C)",
        "cases": entries + base_entries,
        "comparisons": comps,
        "comparison_note": "ratio = ftm_jax hand configurations/s over MuJoCo C's, both measured "
                           "in this run (each case in its own fresh subprocess)",
        "headline": headline,
    })
    path = common.write_result(NAME, device, dt, payload)
    written.append(path)
    print(f"[kinematics] {dt}: wrote {path}")
    for e in entries + base_entries:
      if "error" in e:
        print(f"    {e['name']:<20} n={e['n']!s:<8} ERROR")
        continue
      print(f"    {e['name']:<20} n={e['n']!s:<8} median {e['time_s']['median']:.4g} s  "
            f"{e['throughput_items_per_s']:.4g} hand-configs/s  compile {e['compile_s']:.3g} s  "
            f"peak {(e.get('peak_memory_bytes') or 0) / 2**20:.0f} MiB")
    if headline:
      print("    headline: " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                        for k, v in headline.items()), flush=True)
  return written
