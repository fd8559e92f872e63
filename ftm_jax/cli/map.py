"""``ftm-jax map``: build FtM maps of a hand's fingers, with a summary table and pictures.

    ftm-jax map [--hand SPEC] [--finger a,b] [--voxel-size M] [--candidates N] [--refine K]
                [--out DIR] [--no-plot] [--force]

Every argument is checked, and every output path, before the build starts. The outputs (one map per
finger, ``summary.json``, the pictures) are written together: an interrupted or failed run leaves
``--out`` as it was.
"""

from __future__ import annotations

import json
import time
import warnings

from ftm_jax import files
from ftm_jax.cli import common

#: Candidates per finger when ``--candidates`` is not given (build_map's default for "sample").
DEFAULT_CANDIDATES = 1 << 20


def add_parser(sub) -> None:
  """Register the ``map`` subcommand.

  Args:
    sub: the parent parser's subparsers.
  """
  m = sub.add_parser("map", help="build FtM maps of a hand's fingers")
  m.add_argument("--hand", default="shadow", type=common.HandArg(),
                 help="bundled hand name or hand spec TOML (default: the bundled Shadow Hand)")
  m.add_argument("--finger", help="comma-separated finger names (default: all)")
  m.add_argument("--voxel-size", type=common.LENGTH, default=0.002,
                 help="voxel edge in metres (0.002)")
  m.add_argument("--candidates", type=common.CANDIDATES, default=None,
                 help="sample: configurations per finger, below 2^32 (default 2^20); ik: seeds per "
                 "voxel (16)")
  m.add_argument("--method", choices=("sample", "ik"), default="sample")
  m.add_argument("--model", choices=("projection", "equilibrium"), default="projection")
  m.add_argument("--gravity", action="store_true", help="include gravity torques")
  m.add_argument("--seed", type=common.SEED, default=0, help="random seed (any integer; 0)")
  m.add_argument("--chunk-size", type=common.CHUNK, default=None,
                 help="candidates per chunk (default: 16384 on CPU, 65536 on a GPU)")
  m.add_argument("--refine", type=common.REFINE, default=0, metavar="K",
                 help="nullspace refinement of every voxel's best candidate: K gradient steps "
                 "(default 0: off)")
  m.add_argument("--out", default="out/map", type=common.PathArg("out_dir", "an output directory"),
                 help="output directory (default out/map)")
  m.add_argument("--no-plot", action="store_true")
  m.add_argument("--force", action="store_true", help="overwrite existing outputs")
  m.add_argument("--quiet", action="store_true", help="no progress bar")
  m.set_defaults(func=run)


def _candidates_text(args) -> str:
  """The candidate count as the header states it (the default spelled out when none was given)."""
  if args.candidates is not None:
    return str(args.candidates)
  return "2^20 per finger (default)" if args.method == "sample" else "16 seeds per voxel (default)"


def run(args) -> int:
  """Build the maps, save them, print the summary, draw the pictures.

  Args:
    args: the parsed arguments.

  Returns:
    The exit status.
  """
  from ftm_jax.hand.model import load_hand

  hand = load_hand(args.hand)
  names = common.check_fingers(hand, common.finger_list(args.finger) or list(hand.fingers),
                               "--finger")
  common.check_voxel_size(hand, names, args.voxel_size)
  common.check_chunk(hand, names, args.candidates, args.chunk_size, args.method,
                     DEFAULT_CANDIDATES)
  out = args.out
  outputs = [f"{n}.npz" for n in names] + ["summary.json"]
  if not args.no_plot:
    outputs += ["hand_ftm.png"] + [f"{n}_slices.png" for n in names]
  transaction = common.prepare_outputs(out, outputs, args.force)

  import jax
  from ftm_jax.io.report import ProgressBar, summary_table
  from ftm_jax.maps.build import CoverageWarning, build_map

  print(f"ftm-jax map: hand '{hand.name}' ({hand.source}), fingers {names}, voxel "
        f"{args.voxel_size * 1000:g} mm, method {args.method}, candidates "
        f"{_candidates_text(args)}, "
        f"device {jax.default_backend()}", flush=True)
  with common.transaction(transaction) as staged:
    bar = None if args.quiet else ProgressBar("  building")
    t0 = time.perf_counter()
    with warnings.catch_warnings():  # thin coverage is reported below the summary table
      warnings.simplefilter("ignore", CoverageWarning)
      maps = build_map(hand, names, voxel_size=args.voxel_size, candidates=args.candidates,
                       method=args.method, key=common.seed_key(args.seed),
                       chunk_size=args.chunk_size, model=args.model, gravity=args.gravity,
                       progress=bar, refine=args.refine)
    wall = time.perf_counter() - t0
    rows = []
    for n, m in maps.items():
      m.save(staged.stage(f"{n}.npz"), overwrite=True)
      rows.append(m.summary())
    meta = next(iter(maps.values())).metadata
    summary = {"hand": hand.name, "spec": str(hand.source), "voxel_size_m": args.voxel_size,
               "method": args.method, "candidates": args.candidates, "seed": args.seed,
               "device": jax.default_backend(), "compile_seconds": meta["compile_seconds"],
               "run_seconds": meta["run_seconds"], "fingers": rows}
    files.write_text(staged.stage("summary.json"), json.dumps(summary, indent=2))
    if not args.no_plot:
      from ftm_jax.io import plots
      plots.hand_figure(maps, staged.stage("hand_ftm.png"),
                        title=f"{hand.name}: FtM of every finger ({args.voxel_size * 1000:g} mm "
                        "voxels)")
      for n, m in maps.items():
        plots.slice_figure(m, staged.stage(f"{n}_slices.png"))
  print()
  print(summary_table(rows))
  for r in rows:
    for text in r["warnings"]:
      print(f"warning: {r['finger']}: {text}")
  print(f"\ncompile {meta['compile_seconds']:.1f} s, run {meta['run_seconds']:.2f} s "
        f"(all fingers in one compiled call), wall {wall:.1f} s")
  print(f"wrote {len(maps)} maps, summary.json" + ("" if args.no_plot else " and pictures")
        + f" to {out}/")
  return 0

