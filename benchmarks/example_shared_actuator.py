"""The shared-actuator example's index map (assets/examples/shared_actuator_index.toml): a Fig. 5-style
slice figure to docs/figures/shared_actuator_index.png and a comparison with the unconstrained index
map of the bundled hand at the same settings (same key, grid and candidates).

Run: ``python -m benchmarks.example_shared_actuator [--voxel-size 0.004 --candidates 32768]``.
Prints FtM and FI max/median of both maps and the voxel-wise comparison of the un-normalised score
JLI*R*FI (constraints only shrink the tendon-force set, so it cannot grow; FtM is normalised by
each map's own R_max and need not be voxel-wise smaller).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--voxel-size", type=float, default=0.004)
  ap.add_argument("--candidates", type=int, default=1 << 15)
  ap.add_argument("--chunk-size", type=int, default=1 << 13)
  ap.add_argument("--out", default=str(ROOT / "docs" / "figures" / "shared_actuator_index.png"))
  args = ap.parse_args(argv)
  import ftm_jax
  from ftm_jax.io.plots import slice_figure
  from ftm_jax.maps import build_map
  kw = dict(key=jax.random.key(0), voxel_size=args.voxel_size, candidates=args.candidates,
            chunk_size=args.chunk_size)
  hand = ftm_jax.load_hand(ROOT / "assets" / "examples" / "shared_actuator_index.toml")
  mc = build_map(hand, "index", **kw)
  mu = build_map(ftm_jax.load_hand("shadow"), "index", **kw)
  Path(args.out).parent.mkdir(parents=True, exist_ok=True)
  slice_figure(mc, args.out, title="index finger, shared actuator f1 + f5 <= 100 N")
  r = mc.reachable & mu.reachable
  stats = lambda m, f: {"max": float(f[m.reachable].max()), "median": float(np.median(f[m.reachable]))}
  sc, su = (mc.fi * mc.radius * mc.jli)[r], (mu.fi * mu.radius * mu.jli)[r]
  out = {
      "settings": {"voxel_size": args.voxel_size, "candidates": args.candidates},
      "same_reachable_voxels": bool(np.array_equal(mc.reachable, mu.reachable)),
      "voxels": int(r.sum()),
      "shared": {"ftm": stats(mc, mc.ftm), "fi": stats(mc, mc.fi), "r_max": float(mc.r_max)},
      "unconstrained": {"ftm": stats(mu, mu.ftm), "fi": stats(mu, mu.fi), "r_max": float(mu.r_max)},
      "score_leq_voxelwise": bool((sc <= su * (1 + 1e-4) + 1e-6).all()),
      "score_ratio_max": float(np.max(sc / np.maximum(su, 1e-30))),
      "ftm_leq_voxelwise_fraction": float(np.mean(mc.ftm[r] <= mu.ftm[r] * (1 + 1e-4))),
      "finite": bool(np.isfinite(mc.ftm).all() and np.isfinite(mc.fi).all()),
      "figure": args.out,
  }
  print(json.dumps(out, indent=1))


if __name__ == "__main__":
  main()
