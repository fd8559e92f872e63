"""The ``ftm-jax`` command line.

    ftm-jax map   [--hand SPEC] [--finger a,b] [--voxel-size M] [--candidates N] [--refine K]
                  [--out DIR]
    ftm-jax plot  MAP_OR_DIR --out FIG.png
    ftm-jax pose  MAP X Y Z [--hand SPEC] [--json]          (ftm_jax.cli.pose)
    ftm-jax grasp [--object sphere --radius R --fingers a,b,c] [--maps DIR] [--pso]
                                                            (ftm_jax.cli.grasp)

Errors in what the user gave (a spec, a file, an argument) print one ``error:`` line naming the file,
the finger and the field, and exit with status 2, without a traceback. Nothing existing is overwritten
unless ``--force`` is given.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from ftm_jax.errors import FtmError

EXIT_USAGE = 2


def _fingers(arg):
  if arg is None:
    return None
  names = [s.strip() for s in arg.split(",") if s.strip()]
  return names or None


def _check_outputs(paths, force):
  existing = [str(p) for p in paths if Path(p).exists()]
  if existing and not force:
    raise FtmError(f"would overwrite {existing}; pass --force to replace them, or choose another "
                   "--out", source=Path(existing[0]).parent)


def cmd_map(args) -> int:
  import jax
  from ftm_jax.hand.model import load_hand
  from ftm_jax.io.report import ProgressBar, summary_table
  from ftm_jax.maps.build import build_map

  hand = load_hand(args.hand)
  names = _fingers(args.finger) or list(hand.fingers)
  out = Path(args.out)
  if out.exists() and not out.is_dir():
    raise FtmError("exists and is not a directory", source=out, field="--out")
  files = [out / f"{n}.npz" for n in names] + [out / "summary.json"]
  if not args.no_plot:
    files += [out / "hand_ftm.png"] + [out / f"{n}_slices.png" for n in names]
  _check_outputs(files, args.force)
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


def cmd_plot(args) -> int:
  from ftm_jax.io import plots
  from ftm_jax.maps.ftm_map import load_map, load_maps

  src = Path(args.map)
  maps = load_maps(src) if src.is_dir() else {None: load_map(src)}
  out = Path(args.out)
  if len(maps) == 1:
    m = next(iter(maps.values()))
    targets = [out, out.with_name(out.stem + "_3d" + out.suffix)]
    _check_outputs(targets, args.force)
    plots.slice_figure(m, targets[0], axis=args.axis, index=args.index)
    plots.hand_figure({m.finger: m}, targets[1])
  else:
    targets = [out] + [out.with_name(f"{out.stem}_{n}{out.suffix}") for n in maps]
    _check_outputs(targets, args.force)
    plots.hand_figure(maps, out)
    for n, m in maps.items():
      plots.slice_figure(m, out.with_name(f"{out.stem}_{n}{out.suffix}"), axis=args.axis,
                         index=args.index)
  print("wrote " + ", ".join(str(t) for t in targets))
  return 0


def cmd_grasp(args) -> int:
  from ftm_jax.cli.grasp import run
  return run(args)


def build_parser() -> argparse.ArgumentParser:
  p = argparse.ArgumentParser(prog="ftm-jax", description="Fingertip Manipulability maps of "
                              "tendon-driven hands (Li et al., RA-L 2024).")
  sub = p.add_subparsers(dest="command", required=True)

  from ftm_jax.cli.grasp import add_arguments as grasp_arguments
  gr = sub.add_parser("grasp", help="object pose and finger assignment maximising the product of "
                      "FtM (paper Sec. V, eqs. 32-33) by gradient search")
  grasp_arguments(gr)
  gr.set_defaults(func=cmd_grasp)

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
  m.set_defaults(func=cmd_map)

  pl = sub.add_parser("plot", help="plot a saved map (file) or maps (directory)")
  pl.add_argument("map")
  pl.add_argument("--out", required=True)
  pl.add_argument("--axis", type=int, choices=(0, 1, 2), default=None)
  pl.add_argument("--index", type=int, default=None)
  pl.add_argument("--force", action="store_true")
  pl.set_defaults(func=cmd_plot)

  po = sub.add_parser("pose", help="best stored pose of a saved finger map for a fingertip target, "
                      "refined by IK, with its metrics")
  po.add_argument("map", help="a saved finger map (.npz)")
  po.add_argument("xyz", nargs=3, type=float, metavar=("X", "Y", "Z"),
                  help="fingertip target in the hand frame (m)")
  po.add_argument("--hand", default=None, help="hand spec TOML or bundled name (default: from the "
                  "map's metadata, 'hand_source' if that file exists, else the bundled 'hand')")
  po.add_argument("--iterations", type=int, default=32, help="most DLS refinement steps (32)")
  po.add_argument("--json", action="store_true", help="print the result as JSON")
  po.set_defaults(func=cmd_pose)
  return p


def cmd_pose(args) -> int:
  from ftm_jax.cli.pose import run
  return run(args)


def main(argv=None) -> int:
  parser = build_parser()
  args = parser.parse_args(argv)
  try:
    return args.func(args)
  except FtmError as e:
    print(f"error: {e}", file=sys.stderr)
    return EXIT_USAGE
  except KeyboardInterrupt:
    print("interrupted", file=sys.stderr)
    return 130


if __name__ == "__main__":
  sys.exit(main())
