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
The MuJoCo loop is :func:`benchmarks.baselines.mujoco_fingertips`.
"""

from __future__ import annotations

import numpy as np

from benchmarks import baselines, common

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


def _mjx_case(case: dict) -> dict:
  import jax
  import jax.numpy as jnp
  from ftm_jax.hand.kinematics import compiled_kinematics
  from ftm_jax.hand.model import load_hand

  dtype = case["dtype"]
  common.require_dtype(dtype)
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
  res, out, memory = common.measure(lambda: batched(mx, qs), case, n)
  res["model_dtype"] = str(fdt)
  res["fingers"] = list(names)
  res["nq"], res["nv"], res["nbody"] = int(hand.mj_model.nq), int(hand.mj_model.nv), int(
      hand.mj_model.nbody)
  # agreement with MuJoCo C on the first configurations (not timed)
  k = min(AGREEMENT_CONFIGS, n)
  ref = baselines.mujoco_fingertips(hand, {f: qs_np[f][:k] for f in names})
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
  res, _, memory = common.measure(lambda: baselines.mujoco_fingertips(hand, qs), case, n)
  res["model_dtype"] = "float64"
  res["calls_per_item"] = ("mj_kinematics, mj_comPos, mj_crb, mj_fullM, "
                           f"{len(hand.fingers)} x mj_jac")
  res["_memory"] = memory
  return res


def run_case(case: dict) -> dict:
  return common.dispatch(case, {"ftm_jax": _mjx_case, "mujoco": _mujoco_case})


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
  common.copy_fields(e, r, common.TIMING_FIELDS + (
      "model_dtype", "agreement", "calls_per_item", "fingers", "nq", "nv", "nbody")
      + common.WORKER_FIELDS)
  e.update(common.peak_memory_fields(r))
  e["items_unit"] = "hand configurations (5 fingers each)"
  return e


def main(args) -> list:
  p = common.plan(args, FULL, QUICK,
                  ("sizes", "chunked_sizes", "mujoco_sample", "repeats", "max_seconds"))
  p["seed"] = args.seed
  p["chunk"] = args.chunk
  dtypes = ["f32", "f64"] if args.dtype == "both" else [args.dtype]
  started, load0 = common.utc_now(), common.load_average()
  isolate = not (args.quick or args.no_isolate)
  print(f"[kinematics] plan: {p}, dtypes {dtypes}", flush=True)
  rep = dict(repeats=p["repeats"], min_repeats=min(3, p["repeats"]), max_seconds=p["max_seconds"],
             seed=p["seed"])
  base_results = []
  if not args.no_baselines:
    base_results = common.run_cases(MODULE, [dict(kind="mujoco", n=p["mujoco_sample"],
                                                  label="mujoco", **rep)], x64=True,
                                    isolate=isolate)
  per_dtype = {}
  for dt in dtypes:
    cases = [dict(kind="ftm_jax", n=n, dtype=dt, label=f"ftm_jax/mjx n={n}", **rep)
             for n in p["sizes"]]
    cases += [dict(kind="ftm_jax", n=n, dtype=dt, chunk=p["chunk"],
                   label=f"ftm_jax/mjx-chunked n={n}", **rep) for n in p["chunked_sizes"]]
    per_dtype[dt] = common.run_cases(MODULE, cases, x64=(dt == "f64"), isolate=isolate)
  everything = base_results + [r for rs in per_dtype.values() for r in rs]
  device = common.device_tag(args, everything)
  base_entries = [_entry(r) for r in base_results]
  written = []
  for dt, rs in per_dtype.items():
    entries = [_entry(r) for r in rs]
    headline = {}
    ok = [e for e in entries if e.get("throughput_items_per_s")]
    if ok:
      best = max(ok, key=lambda e: e["throughput_items_per_s"])
      headline = {"ftm_jax_case": f"{best['name']} n={best['n']}",
                  "ftm_jax_hand_configs_per_s": best["throughput_items_per_s"],
                  **common.speedups(best, base_entries, "hand_configs")}
    payload = common.header(NAME, args, everything, started, load0)
    payload.update({
        "sizes": p,
        "workload": {"hand": "ftm_jax.hand.model.load_hand('shadow')",
                     "items": "one hand configuration = all 5 fingers' tip (3), Jacobian (3xm) and "
                              "mass block (mxm) in the hand frame",
                     "configs": "every finger joint ~ U(inner 98% of its range), others at qpos0"},
        **common.comparison_fields(
            entries, base_entries, "f64 (MuJoCo C)",
            "ratio = ftm_jax hand configurations/s over MuJoCo C's, both measured in this run "
            "(each case in its own fresh subprocess)", headline),
    })
    written.append(common.write_and_report(NAME, device, dt, payload, "hand-configs/s", 20))
  return written
