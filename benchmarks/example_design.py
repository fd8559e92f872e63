"""Before/after maps of the index finger's moment-arm optimisation (issue 7, item 3).

The paper's design (``C = 0.01 C4``, tendons 0.5-100 N) and the moment arms optimised by
``ftm_jax.optimize_design`` for (a) the mean FtM over the reachable workspace (the paper's
task-independent score) and (b) the mean FtM at the reachable voxels of a box under the palm, with
the moment arms within 5-15 mm and their sum fixed at the paper's (C4's sign pattern kept). The
optimised designs are read from the ``optimize`` case of ``benchmarks/results/design-cpu-f32.json``
(``python -m benchmarks design --cases optimize``), or optimised anew with ``--optimize``.

Every map is rebuilt here with the optimiser's own settings (grid, candidate count, key; DMI
normalised by the paper's design's R_max), so the scores below equal the benchmark's rebuilt scores;
each design is scored on both objectives. Writes to ``docs/figures/`` (PNG):

* ``design_index_paper.png``, ``design_index_opt_workspace.png``, ``design_index_opt_under_palm.png``:
  Fig. 5-style slices (FI, DMI, FI x DMI, JLI, FtM; :func:`ftm_jax.io.plots.slice_figure`) of the
  plane y = 0 (the finger's plane at zero abduction, through the under-palm box), each panel on its
  own colour scale;
* ``design_index_ftm_before_after.png``: the FtM of the three maps on one colour scale, and the
  optimised minus the paper's, with the under-palm box drawn;
* ``design_index_summary.json``: the designs, scores, gains and bound checks.

    python -m benchmarks.example_design [--optimize --steps 40] [--out docs/figures]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "design-cpu-f32.json"
FINGER = "index"
RUNS = {"workspace": "moment_arms/workspace", "under_palm": "moment_arms/under_palm"}


def _stored_designs(path: Path) -> tuple[dict, dict]:
  """Optimised moment arms (m) per objective from a design result file, and its optimize sizes."""
  doc = json.loads(path.read_text())
  case = next(e for e in doc["cases"] if e.get("kind") == "optimize" and "error" not in e)
  out = {}
  for name, run in RUNS.items():
    r = case["runs"][run]
    full = r.get("design_full_precision")
    out[name] = {"moment_arms": (np.asarray(full["moment_arms_m"]) if full else
                                 np.asarray(r["moment_arms_mm"]) / 1000.0),
                 "full_precision": bool(full), "benchmark_score_paper": r["score_paper"],
                 "benchmark_score_optimised": r["score_optimised"], "benchmark_gain": r["gain"]}
  return out, {**doc["sizes"], "date": doc.get("date")}


def _comparison_figure(maps: dict, path: Path, axis: int, index: int, box, titles: dict) -> Path:
  """FtM slices of several maps on one colour scale, plus each optimised map minus the first."""
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  from matplotlib.patches import Rectangle

  names = list(maps)
  base = maps[names[0]]
  plane = [a for a in range(3) if a != axis]
  extent = []
  for a in plane:
    lo = (base.origin[a] - base.voxel_size / 2) * 1000
    extent += [lo, lo + base.shape[a] * base.voxel_size * 1000]
  sl = {n: np.where(np.take(m.reachable, index, axis=axis),
                    np.take(m.ftm, index, axis=axis).astype(float), np.nan)
        for n, m in maps.items()}
  vmax = float(np.nanpercentile(np.concatenate([v[np.isfinite(v)] for v in sl.values()]), 99))
  ncol = len(names) + len(names) - 1
  fig, axs = plt.subplots(1, ncol, figsize=(3.9 * ncol, 3.9), constrained_layout=True)

  def draw_box(ax):
    lo, hi = np.asarray(box[0]) * 1000, np.asarray(box[1]) * 1000
    ax.add_patch(Rectangle((lo[plane[0]], lo[plane[1]]), hi[plane[0]] - lo[plane[0]],
                           hi[plane[1]] - lo[plane[1]], fill=False, ec="red", lw=1.2, ls="--"))

  for ax, n in zip(axs, names):
    im = ax.imshow(sl[n].T, origin="lower", extent=extent, cmap="viridis", vmin=0, vmax=vmax,
                   interpolation="nearest")
    ax.set_title(titles[n], fontsize=9)
    draw_box(ax)
    fig.colorbar(im, ax=ax, shrink=0.8, label="FtM (N), one scale")
  diffs = {n: sl[n] - sl[names[0]] for n in names[1:]}
  dmax = float(np.nanpercentile(np.abs(np.concatenate([d[np.isfinite(d)]
                                                       for d in diffs.values()])), 99))
  for ax, n in zip(axs[len(names):], names[1:]):
    im = ax.imshow(diffs[n].T, origin="lower", extent=extent, cmap="RdBu_r", vmin=-dmax,
                   vmax=dmax, interpolation="nearest")
    ax.set_title(f"{titles[n].splitlines()[0]}\nminus the paper's design", fontsize=9)
    draw_box(ax)
    fig.colorbar(im, ax=ax, shrink=0.8, label="FtM difference (N)")
  for ax in axs:
    ax.set_xlabel(f"{'XYZ'[plane[0]]} (mm)")
    ax.set_ylabel(f"{'XYZ'[plane[1]]} (mm)")
  coord = base.origin[axis] + base.voxel_size * index
  fig.suptitle(f"index finger FtM, slice {'XYZ'[axis]} = {coord * 1000:.1f} mm (red: the "
               "under-palm task box); DMI normalised by the paper's design's R_max")
  path.parent.mkdir(parents=True, exist_ok=True)
  fig.savefig(path, dpi=110)
  plt.close(fig)
  return path


def main(argv=None) -> dict:
  p = argparse.ArgumentParser(prog="python -m benchmarks.example_design", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--out", default=str(ROOT / "docs" / "figures"), help="output folder")
  p.add_argument("--results", default=str(RESULTS), help="design result file with the optimised "
                 "designs (its optimize case)")
  p.add_argument("--optimize", action="store_true", help="optimise anew instead of reading the "
                 "designs from --results")
  p.add_argument("--steps", type=int, default=40, help="optimiser steps with --optimize")
  p.add_argument("--candidates", type=int, default=None, help="candidates (default: the result "
                 "file's opt_candidates, else 2^14)")
  p.add_argument("--voxel-size", type=float, default=None, help="voxel edge (m; default: the "
                 "result file's, else 0.004)")
  p.add_argument("--seed", type=int, default=None)
  args = p.parse_args(argv)

  import jax

  from benchmarks.bench_design import ARM_BOUNDS, UNDER_PALM
  from ftm_jax.design import objective as O
  from ftm_jax.design import optimize as opt
  from ftm_jax.hand.model import load_hand
  from ftm_jax.io import plots
  from ftm_jax.maps import build_map, make_grid, workspace_bounds

  t_start = time.perf_counter()
  stored, sizes = ({}, {}) if args.optimize else _stored_designs(Path(args.results))
  voxel = args.voxel_size or sizes.get("voxel_size", 0.004)
  n = args.candidates or sizes.get("opt_candidates", 1 << 14)
  seed = args.seed if args.seed is not None else sizes.get("seed", 0)
  chunk = min(n, sizes.get("chunk", 1 << 14))
  key = jax.random.key(seed)
  hand = load_hand("shadow")
  # the optimiser's grid (optimize_design's default sizing) and settings
  lo, hi = workspace_bounds(hand, [FINGER], key=jax.random.split(key)[0])[FINGER]
  grid = make_grid(lo, hi, voxel, margin_fraction=0.03)
  settings = dict(voxel_size=voxel, candidates=n, chunk_size=chunk, key=key,
                  grids={FINGER: grid})
  paper = build_map(hand, FINGER, **settings)
  r_ref = float(paper.r_max)
  objectives = {"workspace": O.workspace_objective(grid),
                "under_palm": O.points_objective(grid, O.box_points(paper, *UNDER_PALM))}
  initial = O.initial_design(hand, FINGER)
  bounds = opt.resolve_bounds(hand, FINGER, initial,
                              opt.Bounds(moment_arms=ARM_BOUNDS, arm_budget="initial"))
  designs = {}
  for name in RUNS:
    if args.optimize:
      res = opt.optimize_design(hand, FINGER, objective=objectives[name], params=("moment_arms",),
                                bounds=opt.Bounds(moment_arms=ARM_BOUNDS, arm_budget="initial"),
                                steps=args.steps, learning_rate=0.05, grid=grid, **{
                                    k: v for k, v in settings.items() if k != "grids"})
      arms, source = np.asarray(res.design.moment_arms), f"optimize_design, {args.steps} steps"
    else:
      arms = stored[name]["moment_arms"]
      source = f"{args.results} (optimize case, {sizes.get('opt_steps')} steps, {sizes.get('date')})"
      if not stored[name]["full_precision"]:  # stored in mm to 1 um: back onto the budget
        arms = opt.project(initial._replace(moment_arms=arms), bounds).moment_arms
        source += "; moment arms rounded to 1 um, projected back onto the bounds"
    d = initial._replace(moment_arms=arms)
    designs[name] = {"design": d, "source": source,
                     "within_bounds": opt.within_bounds(d, bounds),
                     "sign_pattern_kept": bool(np.array_equal(
                         np.sign(O.sign_pattern(hand, FINGER) * arms),
                         O.sign_pattern(hand, FINGER)))}
  maps = {"paper": paper}
  for name, v in designs.items():
    maps[f"opt_{name}"] = build_map(O.design_hand(hand, FINGER, v["design"]), FINGER,
                                    r_max={FINGER: r_ref}, **settings)
  scores = {m: {o: O.score_map(mp, obj) for o, obj in objectives.items()} for m, mp in maps.items()}
  gains = {m: {o: scores[m][o] / scores["paper"][o] - 1 for o in objectives} for m in maps
           if m != "paper"}
  out = Path(args.out)
  # the plane y = 0: through the finger at zero abduction and through the under-palm box
  axis, index = 1, int(np.argmin(np.abs(grid.origin[1] + grid.voxel_size * np.arange(grid.shape[1]))))
  label = {"workspace": "the workspace", "under_palm": "the box under the palm"}
  titles = {"paper": f"paper's design (C = 0.01 C4): workspace {scores['paper']['workspace']:.3f} N, "
                     f"under palm {scores['paper']['under_palm']:.3f} N"}
  for name in RUNS:
    m = f"opt_{name}"
    titles[m] = (f"optimised for {label[name]}: workspace {scores[m]['workspace']:.3f} N "
                 f"({100 * gains[m]['workspace']:+.1f} %), under palm "
                 f"{scores[m]['under_palm']:.3f} N ({100 * gains[m]['under_palm']:+.1f} %)")
  files = []
  for m, mp in maps.items():
    files.append(plots.slice_figure(
        mp, out / f"design_index_{m}.png", axis=axis, index=index,
        title=f"index finger, {titles[m]}\n(slice y = 0; each panel on its own colour scale; DMI "
              f"normalised by the paper's design's R_max)"))
  short = {"paper": "paper's design\n" + titles["paper"].split(": ", 1)[1].replace(", ", "\n"),
           **{f"opt_{k}": f"optimised for {label[k]}\n" + titles[f"opt_{k}"].split(": ", 1)[1]
              .replace(", ", "\n") for k in RUNS}}
  files.append(_comparison_figure(maps, out / "design_index_ftm_before_after.png", axis, index,
                                  UNDER_PALM, short))
  summary = {
      "finger": FINGER, "voxel_size_m": voxel, "candidates": n, "seed": seed, "r_ref": r_ref,
      "grid": {"origin": np.asarray(grid.origin).tolist(), "shape": list(grid.shape)},
      "objective_voxels": {o: int(np.count_nonzero(np.asarray(obj.weights).reshape(grid.shape)
                                                   * paper.reachable)) for o, obj
                           in objectives.items()},
      "bounds": {"moment_arms_m": list(ARM_BOUNDS), "arm_budget_m": bounds["arm_budget"],
                 "under_palm_box_m": UNDER_PALM},
      "scores_N": scores, "gains_over_paper": gains,
      "designs": {k: {"moment_arms_mm": (1000 * np.asarray(v["design"].moment_arms)).round(3)
                      .tolist(), "sum_mm": float(1000 * np.sum(v["design"].moment_arms)),
                      "min_nonzero_mm": float(1000 * np.min(v["design"].moment_arms[
                          bounds["mask"]])),
                      "max_mm": float(1000 * np.max(v["design"].moment_arms)),
                      "within_bounds": v["within_bounds"],
                      "sign_pattern_kept": v["sign_pattern_kept"], "source": v["source"]}
                  for k, v in designs.items()},
      "benchmark_rebuilt": {k: {kk: v[kk] for kk in ("benchmark_score_paper",
                                                      "benchmark_score_optimised",
                                                      "benchmark_gain")}
                            for k, v in stored.items()},
      "figures": [str(f.relative_to(ROOT)) if f.is_relative_to(ROOT) else str(f) for f in files],
      "seconds": time.perf_counter() - t_start,
  }
  (out / "design_index_summary.json").write_text(json.dumps(summary, indent=2))
  for m in maps:
    print(f"{m:16s}: workspace {scores[m]['workspace']:.4f} N, under palm "
          f"{scores[m]['under_palm']:.4f} N" + ("" if m == "paper" else
          f"  (gains {100 * gains[m]['workspace']:+.1f} %, {100 * gains[m]['under_palm']:+.1f} %)"))
  for k, v in summary["designs"].items():
    print(f"{k}: within bounds {v['within_bounds']}, sign pattern kept {v['sign_pattern_kept']}, "
          f"sum {v['sum_mm']:.4f} mm, range [{v['min_nonzero_mm']:.3f}, {v['max_mm']:.3f}] mm")
  print("wrote", ", ".join(summary["figures"]), "and design_index_summary.json to", out)
  return summary


if __name__ == "__main__":
  main()
