"""Maps of MJCF tendon hands: C(q) from the tendons' paths against the same hand with C frozen.

Cases (each in a fresh subprocess, which also gives its peak memory), whole hand at 2 mm (one
candidate is one configuration of every finger: the MJX pass, tendons included, is shared by them):

* ``ftm_jax/map C(q) <hand>``: ``build_map`` of a hand driven by its own MJCF tendons and actuators
  (``coupling = "mjcf"``): every candidate also runs MJX's tendon step (lengths, ``ten_J``) and,
  with springs, the passive forces; C(q) = -ten_J^T and the spring bias enter the metrics per
  candidate, in the finger's independent coordinates.
* ``frozen C <hand>`` (the baseline of the row above): the same hand, spec, inputs and limits with
  C frozen at each finger's reference configuration (the spec's ``coupling``) and no springs, i.e.
  the paper's constant-C idealisation: no tendon step. Same candidates, chunk, voxel size and seed,
  measured in the same run.

Hands: the Menagerie Shadow Hand driven by its MJCF (``assets/examples/menagerie_shadow_mjcf.toml``;
its J1/J2 tendons are fixed tendons, so C(q) is constant and both maps must be equal: checked) and the
Tetheria Aero Hand (``assets/examples/tetheria_aero_hand.toml``: spatial tendons wrapping cylinders
with side sites, tendon springs, equality-coupled joints).

Two ``stages`` cases per hand split the MJX pass of the C(q) map: one chunk of ``--chunk`` whole-hand
configurations (uniform in the joint ranges, seed ``--seed``), each cumulative prefix of the pass
(``kinematics``, ``com_pos``, tendon lengths, ``ten_J``, ``passive``, ``crb`` + ``full_m``) jitted
alone and timed (best of the repeats); each stage's cost is the difference to the prefix before it.
Path ``mjx``: MJX's ``tendon`` and ``passive`` over the whole model; path ``ftm_jax``: what the map
runs where it applies, :mod:`ftm_jax.hand.tendons` for the tendons and dofs the fingers need.

One ``interleaved`` case per hand builds both maps in one process and times them alternately
(``ROUNDS`` rounds of C(q) then frozen): the slowdown of each round is between runs seconds apart.
The isolated cases' ratio also carries any drift of the host's speed over the minutes between them
(up to ~25 % on the 2-core hosts of this project).

Throughput is finger-candidates per second of the compiled map program (``run_seconds``), median over
the repeats after a first (compiling) call. Both cases evaluate every candidate in full
(``prune=False``): the exact pruning (``ftm_jax.maps.pruning``) applies to constant C only, so
with the CPU's default it would speed up the frozen-C baseline and not the C(q) map, and the ratio
would no longer be the cost of C(q).
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks import common

NAME = "tendon"
MODULE = "benchmarks.bench_tendon"

SPECS = {"menagerie": "assets/examples/menagerie_shadow_mjcf.toml",
         "aero": "assets/examples/tetheria_aero_hand.toml"}

FULL = dict(voxel_size=0.002, candidates=1 << 18, chunk=1 << 14, repeats=3,
            fingers=["index", "middle", "ring", "little", "thumb"])
#: Alternating rounds of the ``interleaved`` cases.
ROUNDS = 5
QUICK = dict(voxel_size=0.004, candidates=1 << 12, chunk=1 << 12, repeats=1, fingers=["index"])


def _map_case(case: dict) -> dict:
  import jax
  from ftm_jax.hand.model import load_hand
  from ftm_jax.maps import build_map

  hand = load_hand(str(common.ROOT / SPECS[case["spec"]]))
  if case["frozen"]:
    hand = frozen(hand)
  fingers = [f for f in case["fingers"] if f in hand.fingers]
  kw = dict(voxel_size=case["voxel_size"], candidates=case["candidates"],
            chunk_size=case["chunk"], key=jax.random.key(case["seed"]), prune=False)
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
                    "fi_max": float(np.max(m.fi)), "ftm_sum": float(np.sum(m.ftm, dtype=np.float64)),
                    "actuation": hand.finger(n).spec.actuation}
                for n, m in maps.items()}
  return {"fingers": fingers, "items": evaluated, "repeats": len(runs),
          "time_s": {"min": min(runs), "median": med, "max": max(runs), "all": runs},
          "wall_s": {"median": float(np.median(walls)), "all": walls},
          "first_call_s": first_wall, "compile_s": meta["compile_seconds"],
          "throughput_items_per_s": evaluated / med,
          "throughput_best_items_per_s": evaluated / min(runs),
          "time_per_item_s": med / evaluated, "per_finger": per_finger,
          "pruned": meta["pruned"], "dtype": meta["dtype"], "_memory": memory}


def _interleaved_case(case: dict) -> dict:
  """Both maps of a hand in one process, their timed runs alternating (C(q), frozen, C(q), ...):
  each round's ratio is taken between runs seconds apart, so a drift of the host's speed over the
  minutes between the isolated cases does not enter it."""
  import jax
  from ftm_jax.hand.model import load_hand
  from ftm_jax.maps import build_map

  hand = load_hand(str(common.ROOT / SPECS[case["spec"]]))
  hands = {"cq": hand, "frozen": frozen(hand)}
  fingers = [f for f in case["fingers"] if f in hand.fingers]
  kw = dict(voxel_size=case["voxel_size"], candidates=case["candidates"],
            chunk_size=case["chunk"], key=jax.random.key(case["seed"]), prune=False)
  for h in hands.values():
    build_map(h, fingers, **kw)  # compile
  runs = {"cq": [], "frozen": []}
  for _ in range(case["rounds"]):
    for name, h in hands.items():
      maps = build_map(h, fingers, **kw)
      runs[name].append(next(iter(maps.values())).metadata["run_seconds"])
  ratios = [c / f for c, f in zip(runs["cq"], runs["frozen"])]
  return {"rounds": case["rounds"], "run_seconds": runs, "slowdowns": ratios,
          "slowdown_median": float(np.median(ratios)), "slowdown_min": min(ratios),
          "slowdown_max": max(ratios)}


#: The prefixes of the MJX pass the ``stages`` case times, in order.
STAGES = ("kinematics", "com_pos", "tendon lengths", "ten_J", "passive", "crb + full_m")


def _stages_case(case: dict) -> dict:
  import jax
  import jax.numpy as jnp
  from ftm_jax.hand import mjx_import, tendons
  from ftm_jax.hand.kinematics import tendon_selection, ten_jacobian
  from ftm_jax.hand.model import load_hand

  mjx = mjx_import.mjx()
  hand = load_hand(str(common.ROOT / SPECS[case["spec"]]))
  m, mx = hand.mj_model, hand.mjx_model
  lo, hi = m.jnt_range[:, 0], m.jnt_range[:, 1]
  rng = np.random.default_rng(case["seed"])
  qpos = jnp.asarray(lo + (hi - lo) * rng.uniform(0.0, 1.0, (case["chunk"], m.nq)), jnp.float32)
  need, dofs = tendon_selection(hand.chains(tuple(hand.fingers)))
  if case["path"] == "ftm_jax" and tendons.supported(mx, dofs) is not None:
    return {"error": f"ftm_jax.hand.tendons does not apply: {tendons.supported(mx, dofs)}"}

  def prefix(upto: int):
    def one(q):
      d = mjx.kinematics(mx, mjx.make_data(mx).replace(qpos=q))
      out = [jnp.sum(d.xpos)]
      if upto >= 1:
        d = mjx.com_pos(mx, d)
        out.append(jnp.sum(d.cdof))
      if case["path"] == "mjx":
        if upto >= 2:
          d = mjx.tendon(mx, d)
          out.append(jnp.sum(d.ten_length))
        if upto >= 3:
          out.append(jnp.sum(ten_jacobian(d)))
        if upto >= 4:
          out.append(jnp.sum(mjx.passive(mx, d).qfrc_passive))
      elif upto >= 2:
        state = tendons.tendon_state(mx, tendons.frames_from_data(mx, d), q, need, dofs)
        out.append(jnp.sum(state.length))
        if upto >= 3:
          out.append(jnp.sum(state.moment))
        if upto >= 4:
          out.append(jnp.sum(tendons.spring_torque(mx, q, state, need, dofs)))
      if upto >= 5:
        out.append(jnp.sum(mjx.full_m(mx, mjx.crb(mx, d))))
      return sum(out)  # every stage's output is used, so none is left out of the program
    return jax.jit(jax.vmap(one))

  rows, before = [], 0.0
  for i, name in enumerate(STAGES):
    fn = prefix(i)
    fn(qpos).block_until_ready()
    times = []
    for _ in range(case["repeats"]):
      t = time.perf_counter()
      fn(qpos).block_until_ready()
      times.append(time.perf_counter() - t)
    best = min(times)
    rows.append({"stage": name, "cumulative_s": best, "stage_s": best - before})
    before = best
  return {"stages": rows, "chunk": case["chunk"], "ntendon": int(m.ntendon),
          "tendons_computed": len(need) if case["path"] == "ftm_jax" else int(m.ntendon),
          "nwrap": int(m.nwrap), "nv": int(m.nv), "nbody": int(m.nbody)}


def frozen(hand):
  """``hand`` with every finger's C frozen at its reference configuration and no springs."""
  import dataclasses
  fingers = {n: dataclasses.replace(f, chain=dataclasses.replace(f.chain, inputs=None,
                                                                   passive=False))
             for n, f in hand.fingers.items()}
  return dataclasses.replace(hand, fingers=fingers)


def label(case: dict) -> str:
  return ("frozen C " if case["frozen"] else "ftm_jax/map C(q) ") + case["spec"]


def run_case(case: dict) -> dict:
  return common.dispatch(case, {"map": _map_case, "stages": _stages_case,
                                "interleaved": _interleaved_case})


def add_arguments(p) -> None:
  p.add_argument("--candidates", type=int, default=None, help="candidates per finger (2^18)")
  p.add_argument("--voxel-size", dest="voxel_size", type=float, default=None, help="metres (0.002)")
  p.add_argument("--chunk", type=int, default=None, help="candidates per chunk (2^14)")


def _entry(r: dict) -> dict:
  c = r["case"]
  e = {"name": label(c), "label": c.get("label"), "n": c["candidates"],
       "spec": SPECS[c["spec"]], "fingers": c["fingers"], "voxel_size": c["voxel_size"],
       "chunk": c["chunk"]}
  if "error" in r:
    e["error"] = r["error"]
    return e
  common.copy_fields(e, r, common.TIMING_FIELDS + ("per_finger", "wall_s", "dtype", "pruned")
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
  cases = [dict(base, spec=h, frozen=fz, label=label(dict(spec=h, frozen=fz)))
           for h in SPECS for fz in (True, False)]
  cases += [dict(kind="stages", spec=h, path=path, chunk=p["chunk"], repeats=p["repeats"],
                 seed=p["seed"], label=f"stages {h} {path}")
            for h in SPECS for path in ("mjx", "ftm_jax")]
  cases += [dict(base, kind="interleaved", spec=h, rounds=ROUNDS if not args.quick else 1,
                 label=f"interleaved {h}") for h in SPECS]
  results = common.run_cases(MODULE, cases, x64=False, isolate=not args.quick, timeout_s=3000)
  device = common.device_tag(args, results)
  stages, interleaved = {}, {}
  for r in results:
    if r["case"]["kind"] == "interleaved":
      interleaved[r["case"]["spec"]] = {
          k: r.get(k) for k in ("rounds", "run_seconds", "slowdowns", "slowdown_median",
                                "slowdown_min", "slowdown_max", "error")}
    if r["case"]["kind"] == "stages":
      stages.setdefault(r["case"]["spec"], {})[r["case"]["path"]] = {
          k: r.get(k) for k in ("stages", "chunk", "ntendon", "tendons_computed", "nwrap", "nv",
                                "nbody", "error")}
  results = [r for r in results if r["case"]["kind"] == "map"]
  entries = [_entry(r) for r in results]
  by = {e["name"]: e for e in entries}
  timed, baselines, comparisons, headline = [], [], [], {}
  for h in SPECS:
    e, b = by[label(dict(spec=h, frozen=False))], by[label(dict(spec=h, frozen=True))]
    timed.append(e)
    baselines.append(b)
    if e.get("throughput_items_per_s") and b.get("throughput_items_per_s"):
      comparisons.append(common.compare(e, b))
      headline[f"{h}_cq_finger_candidates_per_s"] = e["throughput_items_per_s"]
      headline[f"{h}_frozen_c_finger_candidates_per_s"] = b["throughput_items_per_s"]
      headline[f"{h}_slowdown"] = b["throughput_items_per_s"] / e["throughput_items_per_s"]
    if interleaved.get(h, {}).get("slowdown_median") is not None:
      headline[f"{h}_slowdown_interleaved"] = interleaved[h]["slowdown_median"]
      if h == "menagerie":  # fixed tendons: C(q) is constant, so the two maps must be equal
        headline["menagerie_maps_equal"] = all(
            e["per_finger"][n]["reachable_voxels"] == b["per_finger"][n]["reachable_voxels"]
            and abs(e["per_finger"][n]["ftm_sum"] - b["per_finger"][n]["ftm_sum"])
            <= 1e-5 * max(abs(b["per_finger"][n]["ftm_sum"]), 1.0) for n in e["per_finger"])
  payload = common.header(NAME, args, results, started, load0)
  payload.update({
      "sizes": p,
      "workload": {"items": "one finger candidate: sampled configuration, MJX kinematics (+ tendon "
                            "step and C(q) for coupling='mjcf'), FI/DMI/JLI, voxel selection",
                   "note": "each hand's frozen-C case is the same hand with C fixed at the "
                           "reference configuration and no springs (no tendon step)"},
      "baselines_dtype": "f32",
      "cases": timed + baselines,
      "comparisons": comparisons,
      "comparison_note": "ratio = C(q) map throughput over the frozen-C map's of the same hand, "
                         "fingers, candidates and seed, measured in this run (ratio < 1: slower)",
      "headline": headline,
      "stages": stages,
      "interleaved": interleaved,
      "interleaved_note": "per hand, both maps compiled in one process and timed alternately "
                          "(C(q), frozen) for the rounds: slowdown = C(q) run seconds / the frozen "
                          "run's right after it (robust to the host's speed drifting between the "
                          "isolated cases)",
  })
  return [common.write_and_report(NAME, device, "f32", payload, "finger-candidates/s", 28)]
