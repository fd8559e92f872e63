"""``ftm-jax map``: build FtM maps of a hand's fingers, with a summary table and pictures.

    ftm-jax map [--hand SPEC] [--finger a,b] [--voxel-size M] [--candidates N] [--refine K]
                [--out DIR] [--no-plot] [--force]
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from ftm_jax.cli.common import check_outputs, finger_list
from ftm_jax.errors import FtmError


def add_parser(sub) -> None:
  """Register the ``map`` subcommand."""
  m = sub.add_parser("map", help="build FtM maps of a hand's fingers")
  m.add_argument("--hand", default="shadow", help="bundled hand name or hand spec TOML "
                 "(default: the bundled Shadow Hand)")
  m.add_argument("--finger", help="comma-separated finger names (default: all)")
  m.add_argument("--voxel-size", type=float, default=0.002, help="voxel edge in metres (0.002)")
  m.add_argument("--candidates", type=int, default=None,
                 help="sample: configurations per finger (default 2^20); ik: seeds per voxel (16)")
  m.add_argument("--method", choices=("sample", "ik"), default="sample")
  m.add_argument("--model", choices=("projection", "equilibrium"), default="projection")
  m.add_argument("--gravity", action="store_true", help="include gravity torques")
  m.add_argument("--seed", type=int, default=0)
  m.add_argument("--chunk-size", type=int, default=None,
                 help="candidates per chunk (default: 16384 on CPU, 65536 on a GPU)")
  m.add_argument("--refine", type=int, default=0, metavar="K",
                 help="nullspace refinement of every voxel's best candidate: K gradient steps "
                 "(default 0: off)")
  m.add_argument("--out", default="out/map", help="output directory (default out/map)")
  m.add_argument("--no-plot", action="store_true")
  m.add_argument("--force", action="store_true", help="overwrite existing outputs")
  m.add_argument("--quiet", action="store_true", help="no progress bar")
  m.set_defaults(func=run)



def run(args) -> int:
  """Build the maps, save them, print the summary, draw the pictures."""
  import jax
  from ftm_jax.hand.model import load_hand
  from ftm_jax.io.report import ProgressBar, summary_table
  from ftm_jax.maps.build import build_map

  hand = load_hand(args.hand)
  names = finger_list(args.finger) or list(hand.fingers)
  out = Path(args.out)
  if out.exists() and not out.is_dir():
    raise FtmError("exists and is not a directory", source=out, field="--out")
  files = [out / f"{n}.npz" for n in names] + [out / "summary.json"]
  if not args.no_plot:
    files += [out / "hand_ftm.png"] + [out / f"{n}_slices.png" for n in names]
  check_outputs(files, args.force)
  if args.voxel_size <= 0:
    raise FtmError(f"must be positive, got {args.voxel_size}", field="--voxel-size")
  for flag, value in (("--candidates", args.candidates), ("--chunk-size", args.chunk_size)):
    if value is not None and value <= 0:
      raise FtmError(f"must be positive, got {value}", field=flag)
  print(f"ftm-jax map: hand '{hand.name}' ({hand.source}), fingers {names}, voxel "
        f"{args.voxel_size * 1000:g} mm, method {args.method}, candidates {args.candidates}, "
        f"device {jax.default_backend()}", flush=True)
  bar = None if args.quiet else ProgressBar("  building")
  t0 = time.perf_counter()
  maps = build_map(hand, names, voxel_size=args.voxel_size, candidates=args.candidates,
                   method=args.method, key=jax.random.key(args.seed), chunk_size=args.chunk_size,
                   model=args.model, gravity=args.gravity, progress=bar, refine=args.refine)
  wall = time.perf_counter() - t0
  out.mkdir(parents=True, exist_ok=True)
  rows = []
  for n, m in maps.items():
    m.save(out / f"{n}.npz", overwrite=args.force)
    rows.append(m.summary())
  meta = next(iter(maps.values())).metadata
  print()
  print(summary_table(rows))
  for r in rows:
    for text in r["warnings"]:
      print(f"warning: {r['finger']}: {text}")
  print(f"\ncompile {meta['compile_seconds']:.1f} s, run {meta['run_seconds']:.2f} s "
        f"(all fingers in one compiled call), wall {wall:.1f} s")
  summary = {"hand": hand.name, "spec": str(hand.source), "voxel_size_m": args.voxel_size,
             "method": args.method, "candidates": args.candidates, "seed": args.seed,
             "device": jax.default_backend(), "compile_seconds": meta["compile_seconds"],
             "run_seconds": meta["run_seconds"], "fingers": rows}
  (out / "summary.json").write_text(json.dumps(summary, indent=2))
  if not args.no_plot:
    from ftm_jax.io import plots
    plots.hand_figure(maps, out / "hand_ftm.png",
                      title=f"{hand.name}: FtM of every finger ({args.voxel_size * 1000:g} mm voxels)")
    for n, m in maps.items():
      plots.slice_figure(m, out / f"{n}_slices.png")
  print(f"wrote {len(maps)} maps, summary.json" + ("" if args.no_plot else " and pictures")
        + f" to {out}/")
  return 0
