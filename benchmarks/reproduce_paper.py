"""Paper reproduction: the index finger of the bundled Shadow Hand with the paper's settings.

    python -m benchmarks.reproduce_paper [--candidates N] [--seeds S] [--out PATH]

Settings (paper Sec. IV): C4 with a 10 mm moment arm (docs/conventions.md), every tendon 0.5-100 N, FMV
[0, 0, -1], D of eq. 27, w of eq. 28 (L1 norm), 2 mm voxels, R_max over all of the finger's
candidates. Both candidate methods: ``sample`` (quasi-random configurations binned by voxel) and
``ik`` (DLS IK from random seeds to each voxel centre, the paper's way). Writes
``benchmarks/results/paper-index.json`` with the FI and FtM ranges beside the paper's (FI 38.17-89.32
N, FtM 0-62.67 N), percentiles, and where the largest FI values sit (their DMI).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks import common

PAPER = {"fi_min": 38.17, "fi_max": 89.32, "ftm_min": 0.0, "ftm_max": 62.67,
         "source": "Li et al., RA-L 9(3) 2024, Sec. IV-1 and Fig. 5"}


def describe(m) -> dict:
  r = m.reachable
  fi, ftm, dmi = m.fi[r], m.ftm[r], m.dmi[r]
  pct = lambda a: {str(p): float(np.percentile(a, p)) for p in (0, 1, 5, 50, 95, 99, 100)}
  top = np.argsort(fi)[-max(1, len(fi) // 100):]  # the 1% largest FI
  return {
      "reachable_voxels": int(r.sum()), "candidates_in_grid": int(m.counts.sum()),
      "fi_min": float(fi.min()), "fi_max": float(fi.max()),
      "ftm_min": float(ftm.min()), "ftm_max": float(ftm.max()),
      "fi_percentiles": pct(fi), "ftm_percentiles": pct(ftm),
      "fi_max_where_dmi_at_least_0.1": float(fi[dmi >= 0.1].max()) if (dmi >= 0.1).any() else None,
      "dmi_of_top_1pct_fi": {"median": float(np.median(dmi[top])), "max": float(dmi[top].max())},
      "ftm_max_rel_to_paper": float(ftm.max() / PAPER["ftm_max"] - 1.0),
      "r_max": m.r_max, "run_s": m.metadata["run_seconds"],
      "compile_s": m.metadata["compile_seconds"],
  }


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__)
  p.add_argument("--candidates", type=int, default=1 << 22)
  p.add_argument("--seeds", type=int, default=16)
  p.add_argument("--voxel-size", type=float, default=0.002)
  p.add_argument("--out", default=str(common.RESULTS_DIR / "paper-index.json"))
  args = p.parse_args(argv)
  import jax
  from ftm_jax.hand.model import load_hand
  from ftm_jax.maps import Grid, build_map

  hand = load_hand("shadow")
  started = common.utc_now()
  t0 = time.perf_counter()
  sample = build_map(hand, "index", voxel_size=args.voxel_size, candidates=args.candidates,
                     key=jax.random.key(0))
  grids = {"index": Grid(sample.origin, sample.voxel_size, sample.shape)}
  ik = build_map(hand, "index", voxel_size=args.voxel_size, candidates=args.seeds, method="ik",
                 key=jax.random.key(0), grids=grids, ik_iterations=20)
  both = sample.reachable & ik.reachable
  rel = np.abs(sample.ftm[both] - ik.ftm[both]) / np.maximum(np.maximum(sample.ftm[both],
                                                                        ik.ftm[both]), 1e-12)
  doc = {
      "date": common.utc_now(), "started": started, "wall_s": time.perf_counter() - t0,
      "machine": common.machine_info(), "versions": common.versions(),
      "source": common.source_info(),
      "settings": {"finger": "index", "voxel_size_m": args.voxel_size, "coupling": "0.01 * C4",
                   "f_min_N": 0.5, "f_max_N": 100.0, "fmv": [0, 0, -1], "directions": "eq. 27",
                   "weights": "eq. 28, L1-normalised", "model": "projection (eq. 14)",
                   "sample_candidates": args.candidates, "ik_seeds_per_voxel": args.seeds,
                   "ik_iterations": 20},
      "paper": PAPER, "sample": describe(sample), "ik": describe(ik),
      "methods_agreement": {"voxels_in_both": int(both.sum()),
                            "ftm_rel_diff_median": float(np.median(rel)),
                            "ftm_rel_diff_p90": float(np.percentile(rel, 90)),
                            "ik_ge_sample_fraction": float(np.mean(ik.ftm[both] >= sample.ftm[both]))},
  }
  out = Path(args.out)
  out.parent.mkdir(parents=True, exist_ok=True)
  out.write_text(json.dumps(common._jsonable(doc), indent=1) + "\n")
  for k in ("sample", "ik"):
    d = doc[k]
    print(f"{k}: FI {d['fi_min']:.2f}-{d['fi_max']:.2f} N, FtM {d['ftm_min']:.2f}-{d['ftm_max']:.2f}"
          f" N ({100 * d['ftm_max_rel_to_paper']:+.1f}% vs paper), voxels {d['reachable_voxels']}")
  print(f"agreement: {doc['methods_agreement']}")
  print(f"wrote {out}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
