"""Eq. 16 vs eq. 17 over a finger's workspace: how far the paper's 9-direction FI is from the mean peak
force it approximates, and how direction-sampled estimates converge as the direction set grows.

Workload: the bundled Shadow Hand's index finger (0.01 C4, 0.5-100 N, FMV [0, 0, -1]); its map at the
test suite's small-map settings (4 mm voxels, 2^15 quasi-random candidates, key 0), built in a float32
worker; then, in a float64 worker, at every reachable voxel's stored best q (Jacobian from MuJoCo's C
API, float64, :func:`benchmarks.baselines.mujoco_fingertips`):

* ``eq16``: :func:`ftm_jax.metrics.surface.mean_peak_force_surface` (S = ∂P ∩ {d0.x >= 0}, order 16,
  with its error estimate), and ``eq16_cut`` (S including the cut face);
* ``eq17_paper``: eq. 17 with the paper's 9 directions and weights (2, 1, ..., 1), i.e. the map's FI;
* ``eq17_paper_solid_angle``: the same 9 directions with solid-angle weights;
* for r = 9, 17, 33, 65, 257, 1025, 4097 (``hemisphere_directions`` rings x azimuths (2,4), (4,4),
  (4,8), (8,8), (16,16), (32,32), (64,64), solid-angle weights): ``eq17_solid_angle[r]`` (converges
  to the direction mean (1/2π)∫z dω, not to eq. 16) and ``eq16_directions[r]``, the direction-sampled
  eq. 16 ``sum w z^4/h / sum w z^3/h`` (the radial map's area element dσ = z^3/h dω), which converges
  to eq. 16.

Relative errors against ``eq16`` per voxel: mean (signed), mean |.|, max |.|. Writes
``benchmarks/results/surface-cpu-f64.json`` and ``benchmarks/results/eq16_vs_eq17.png``; the JSON's
``cases`` also time eq. 16 and eq. 17 over all voxels (jit, vmapped in chunks of 64).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from benchmarks import baselines, common

NAME = "surface"
MODULE = "benchmarks.bench_surface"
FINGER = "index"
RINGS = ((2, 4), (4, 4), (4, 8), (8, 8), (16, 16), (32, 32), (64, 64))
FULL = dict(voxel_size=0.004, candidates=1 << 15, rings=RINGS, max_voxels=None, repeats=3,
            max_seconds=20.0)
QUICK = dict(voxel_size=0.004, candidates=1 << 15, rings=RINGS[:5], max_voxels=64, repeats=1,
             max_seconds=5.0)
PLOT = "eq16_vs_eq17.png"
CHUNK = 64


# ------------------------------------------------------------------------------------------ cases

def _map_case(case: dict) -> dict:
  import jax
  from ftm_jax.hand.model import load_hand
  from ftm_jax.maps import build_map
  hand = load_hand("shadow")
  mp = build_map(hand, FINGER, voxel_size=case["voxel_size"], candidates=case["candidates"],
                 key=jax.random.key(0), chunk_size=1 << 13)
  mp.save(case["path"], overwrite=True)
  return {"reachable_voxels": mp.num_reachable, "shape": list(mp.shape), "r_max": mp.r_max,
          "build_seconds": mp.metadata.get("seconds")}


def _stats(est, ref):
  rel = est / ref - 1.0
  return {"mean_rel_err": float(np.mean(rel)), "mean_abs_rel_err": float(np.mean(np.abs(rel))),
          "median_abs_rel_err": float(np.median(np.abs(rel))),
          "max_abs_rel_err": float(np.max(np.abs(rel))), "mean_value_N": float(np.mean(est))}


def _study_case(case: dict) -> dict:
  import jax
  import jax.numpy as jnp
  from ftm_jax.hand.model import load_hand
  from ftm_jax.maps import load_map
  from ftm_jax.metrics import front, surface
  from ftm_jax.metrics.directions import PAPER_WEIGHTS, hemisphere_directions

  common.require_dtype("f64")  # the study runs in float64
  hand = load_hand("shadow")
  mp = load_map(case["path"])
  spec = hand.finger(FINGER).spec
  c, lo, hi = np.asarray(spec.coupling), np.asarray(spec.f_min), np.asarray(spec.f_max)
  d0 = np.asarray(spec.fmv)
  qs = mp.q[mp.reachable]
  if case["max_voxels"]:
    qs = qs[np.random.default_rng(case["seed"]).permutation(len(qs))[:case["max_voxels"]]]
  n = len(qs)
  jac = jnp.asarray(baselines.mujoco_fingertips(hand, {FINGER: qs})[FINGER]["jac"])

  def batched(fn):
    return jax.jit(lambda j: jax.lax.map(fn, j, batch_size=CHUNK))

  eq16_fn = batched(lambda j: surface.surface_integrals(j, c, lo, hi, d0, orders=(16, 8)))
  eq17_fn = batched(lambda j: front.force_index(j, c, lo, hi, spec.directions, PAPER_WEIGHTS))
  t16 = common.time_call(lambda: eq16_fn(jac), repeats=case["repeats"], min_repeats=1,
                         max_seconds=case["max_seconds"])
  t17 = common.time_call(lambda: eq17_fn(jac), repeats=case["repeats"], min_repeats=1,
                         max_seconds=case["max_seconds"])
  t = jax.tree_util.tree_map(np.asarray, t16.pop("result"))
  eq17_paper = np.asarray(t17.pop("result"))
  eq16 = t.integral[:, 0] / t.area[:, 0]
  eq16_lo = t.integral[:, 1] / t.area[:, 1]
  eq16_cut = (t.integral[:, 0] + t.cut_integral[:, 0]) / (t.area[:, 0] + t.cut_area[:, 0])
  out = {"voxels": n, "ok": bool(t.ok.all()),
         "eq16_quadrature_error_estimate_max_rel": float(np.max(np.abs(eq16 - eq16_lo) / eq16)),
         "eq16_mean_N": float(np.mean(eq16)), "eq16_range_N": [float(eq16.min()), float(eq16.max())],
         "eq16_cut_face": _stats(eq16_cut, eq16),
         "cut_face_area_fraction_mean": float(np.mean(t.cut_area[:, 0]
                                                      / (t.area[:, 0] + t.cut_area[:, 0]))),
         "eq17_paper": _stats(eq17_paper, eq16),
         "eq17_paper_vs_eq16_with_cut_face": _stats(eq17_paper, eq16_cut)}
  fi_map = mp.fi[mp.reachable] if not case["max_voxels"] else None
  if fi_map is not None:
    out["eq17_paper_vs_map_fi_float32_max_rel"] = float(np.max(np.abs(eq17_paper / fi_map - 1)))
  rows = []
  ratios = {"eq. 17, paper (r = 9)": eq17_paper / eq16, "eq. 16 with the cut face": eq16_cut / eq16}
  for rings, az in case["rings"]:
    d, w = hemisphere_directions(d0, rings, az)
    est_fn = batched(lambda j, d=d, w=w: surface.surface_mean_from_directions(j, c, lo, hi, d, w))
    e = jax.tree_util.tree_map(np.asarray, est_fn(jac))
    row = {"r": len(d), "rings": rings, "azimuths": az,
           "eq17_solid_angle": _stats(e.force_index, eq16),
           "eq16_directions": _stats(e.surface_mean, eq16),
           "area_directions": _stats(e.area, t.area[:, 0])}
    if (rings, az) == (2, 4):
      out["eq17_paper_solid_angle"] = row["eq17_solid_angle"]
    rows.append(row)
    last = (len(d), e.force_index / eq16, e.surface_mean / eq16)
    print(f"    r={len(d):5d}: eq17 solid-angle {row['eq17_solid_angle']['mean_abs_rel_err']:.4f}, "
          f"eq16 directions {row['eq16_directions']['mean_abs_rel_err']:.4f}", flush=True)
  out["by_r"] = rows
  direction_mean = rows[-1]["eq17_solid_angle"]["mean_rel_err"]
  out["direction_mean_vs_eq16_mean_rel"] = direction_mean
  res = {"study": out}
  res["timing"] = {"eq16": common.summarize(t16, n), "eq17_paper": common.summarize(t17, n)}
  ratios[f"eq. 17, solid angle (r = {last[0]})"] = last[1]
  ratios[f"direction-sampled eq. 16 (r = {last[0]})"] = last[2]
  res["plot"] = str(_plot(out, ratios, case["plot"]))
  return res


def _plot(study: dict, ratios: dict, path: str) -> Path:
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  rows = study["by_r"]
  r = np.array([row["r"] for row in rows])
  fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
  a = ax[0]
  a.loglog(r, [row["eq17_solid_angle"]["mean_abs_rel_err"] for row in rows], "o-",
           label="eq. 17, solid-angle weights (-> direction mean)")
  a.loglog(r, [row["eq16_directions"]["mean_abs_rel_err"] for row in rows], "s-",
           label="direction-sampled eq. 16 (w z^4/h / w z^3/h)")
  a.loglog([9], [study["eq17_paper"]["mean_abs_rel_err"]], "r*", ms=14,
           label="eq. 17, paper's 9 directions and weights (FI)")
  a.loglog(r, [row["area_directions"]["mean_abs_rel_err"] for row in rows], ":", color="gray",
           label="direction-sampled Area(S)")
  a.set_xlabel("number of directions r")
  a.set_ylabel("mean |relative error| vs eq. 16 over the voxels")
  a.set_title(f"index finger, {study['voxels']} voxels (stored best q)")
  a.grid(True, which="both", alpha=0.3)
  a.legend(fontsize=8)
  b = ax[1]
  b.axvline(1.0, color="k", lw=0.8)
  lo = min(float(np.min(v)) for v in ratios.values())
  hi = max(float(np.max(v)) for v in ratios.values())
  bins = np.linspace(lo, hi, 80)
  for label, ratio in ratios.items():
    b.hist(ratio, bins=bins, histtype="step", lw=1.4, label=label)
  b.set_title("per voxel: estimator / eq. 16")
  b.set_xlabel("ratio to eq. 16 (S = ∂P ∩ {d0.x >= 0})")
  b.set_ylabel("voxels")
  b.legend(fontsize=8)
  fig.tight_layout()
  path = Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  fig.savefig(path, dpi=130)
  plt.close(fig)
  return path


def run_case(case: dict) -> dict:
  return common.dispatch(case, {"map": _map_case, "study": _study_case})


# ----------------------------------------------------------------------------------- orchestration

def add_arguments(p) -> None:
  p.add_argument("--max-voxels", type=int, default=None,
                 help="evaluate at most this many voxels (default: all; --quick: 64)")


def main(args) -> list:
  p = common.plan(args, FULL, QUICK, ("repeats", "max_seconds"))
  if getattr(args, "max_voxels", None):  # 0 keeps the default
    p["max_voxels"] = args.max_voxels
  started, load0 = common.utc_now(), common.load_average()
  print(f"[surface] plan: {p}", flush=True)
  with tempfile.TemporaryDirectory(prefix="ftmbench-surface-") as tmp:
    path = str(Path(tmp) / f"{FINGER}.npz")
    base = dict(voxel_size=p["voxel_size"], candidates=p["candidates"], path=path)
    built = common.run_cases(MODULE, [dict(kind="map", label="map (f32)", **base)], x64=False)
    if "error" in built[0]:
      raise RuntimeError(built[0]["error"])
    study = common.run_cases(MODULE, [dict(kind="study", label="eq. 16 vs eq. 17 (f64)",
                                           rings=[list(x) for x in p["rings"]],
                                           max_voxels=p["max_voxels"], seed=args.seed,
                                           repeats=p["repeats"], max_seconds=p["max_seconds"],
                                           plot=str(common.RESULTS_DIR / PLOT), **base)],
                             x64=True)
  everything = built + study
  s = study[0]
  if "error" in s:
    raise RuntimeError(s["error"])
  device = common.device_tag(args, everything)
  n = s["study"]["voxels"]
  entries = []
  for key, label in (("eq16", "ftm_jax/eq16-surface"), ("eq17_paper", "ftm_jax/eq17-paper")):
    e = {"name": label, "n": n, "items_unit": "configurations", **s["timing"][key]}
    mem = s.get("memory", {})
    e["peak_memory_bytes"] = mem.get("host_peak_rss_bytes")
    entries.append(e)
  payload = common.header(NAME, args, everything, started, load0)
  payload.update({
      "sizes": {k: (list(map(list, v)) if k == "rings" else v) for k, v in p.items()},
      "workload": {"finger": "bundled Shadow Hand index finger (0.01 C4, 0.5-100 N, FMV [0,0,-1])",
                   "map": built[0], "configurations": "stored best q of every reachable voxel",
                   "jacobians": "MuJoCo C API, float64"},
      "study": s["study"], "plot": s.get("plot"), "cases": entries,
  })
  out = common.write_result(NAME, device, "f64", payload)
  print(f"[surface] wrote {out} and {s.get('plot')}")
  _print(s["study"])
  return [out]


def _print(st: dict) -> None:
  print(f"    {st['voxels']} voxels, eq. 16 mean {st['eq16_mean_N']:.2f} N "
        f"(range {st['eq16_range_N'][0]:.1f}-{st['eq16_range_N'][1]:.1f} N), quadrature error "
        f"estimate <= {st['eq16_quadrature_error_estimate_max_rel']:.1e}")
  for key in ("eq17_paper", "eq17_paper_solid_angle", "eq16_cut_face"):
    v = st[key]
    print(f"    {key:<24} mean {v['mean_rel_err']:+.4f}  mean|.| {v['mean_abs_rel_err']:.4f}  "
          f"max|.| {v['max_abs_rel_err']:.4f}")
