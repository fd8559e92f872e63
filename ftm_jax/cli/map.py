"""``ftm-jax map``: build FtM maps of a hand's fingers, with a summary table and pictures.

    ftm-jax map [--hand SPEC] [--finger a,b] [--voxel-size M] [--candidates N] [--refine K]
                [--out DIR] [--no-plot] [--force]
                [--processes N | --coordinator HOST:PORT --num-processes N --process-id I]

Every argument is checked, and every output path, before the build starts. The outputs (one map per
finger, ``summary.json``, the pictures) are written together: an interrupted or failed run leaves
``--out`` as it was.

Several processes (:mod:`ftm_jax.cli.launch`, :mod:`ftm_jax.distributed`): ``--processes N``
builds the map with N local processes, one share of the machine's cores each; the cluster options
(or ``FTM_JAX_COORDINATOR``, ``FTM_JAX_NUM_PROCESSES``, ``FTM_JAX_PROCESS_ID``) make this call one
process of a run spanning several hosts. Every process's devices form one mesh over which the
candidate chunks are split; the maps equal the one-process maps for the same seed, and process 0
writes them.
"""

from __future__ import annotations

import contextlib
import json
import time
import warnings
from pathlib import Path

from ftm_jax import distributed, files
from ftm_jax.cli import common, launch

#: Candidates per finger when ``--candidates`` is not given (build_map's default for "sample").
DEFAULT_CANDIDATES = 1 << 20
#: Most processes of one run.
PROCESS_LIMIT = 4096
PROCESSES = common.Whole(1, PROCESS_LIMIT)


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
  m.add_argument("--prune", choices=("auto", "on", "off"), default="auto",
                 help="skip the full metrics of candidates that cannot change the map (exact: the "
                      "same map); auto: on for the CPU, off for accelerators (default: auto)")
  m.add_argument("--out", default="out/map", type=common.PathArg("out_dir", "an output directory"),
                 help="output directory (default out/map)")
  m.add_argument("--no-plot", action="store_true")
  m.add_argument("--force", action="store_true", help="overwrite existing outputs")
  m.add_argument("--quiet", action="store_true",
                 help="no progress (else the seconds elapsed; chunks done when the compile cache "
                      "is off: FTM_JAX_COMPILE_CACHE=off)")
  d = m.add_argument_group(
      "several processes", "one map built by several processes (JAX's multi-process runtime); "
      "on a cluster each option may instead come from the environment variable named")
  d.add_argument("--processes", type=PROCESSES, default=1, metavar="N",
                 help="local processes on this machine, one share of its cores each (default 1)")
  d.add_argument("--coordinator", metavar="HOST:PORT",
                 help="process 0's address, the same for every process, or 'auto' (JAX detects "
                 "SLURM, Open MPI, ...) [FTM_JAX_COORDINATOR]")
  d.add_argument("--num-processes", type=PROCESSES, metavar="N",
                 help="processes in the run [FTM_JAX_NUM_PROCESSES]")
  d.add_argument("--process-id", type=common.Whole(0, PROCESS_LIMIT - 1), metavar="I",
                 help="this process's index, 0 .. N-1; process 0 writes the outputs "
                 "[FTM_JAX_PROCESS_ID]")
  d.add_argument("--timeout", type=common.Whole(1, 86400), metavar="S",
                 help="seconds a process may take to join or stay silent before the run stops "
                 f"with an error (default {distributed.DEFAULT_TIMEOUT}) [FTM_JAX_TIMEOUT]")
  m.set_defaults(func=run)


def _candidates_text(args) -> str:
  """The candidate count as the header states it (the default spelled out when none was given)."""
  if args.candidates is not None:
    return str(args.candidates)
  return "2^20 per finger (default)" if args.method == "sample" else "16 seeds per voxel (default)"


def run(args) -> int:
  """Build the maps, save them, print the summary, draw the pictures; with several processes, start
  and watch them (:func:`ftm_jax.cli.launch.supervise`), or, as one of them, join the run.

  Args:
    args: the parsed arguments.

  Returns:
    The exit status.
  """
  if launch.is_worker():
    c = distributed.cluster()
    if c is not None:
      distributed.initialize(c)
    return _build(args)
  c = distributed.cluster(args.coordinator, args.num_processes, args.process_id, args.timeout)
  if c is None and (args.num_processes is not None or args.process_id is not None):
    raise common.FtmError("--num-processes and --process-id need --coordinator (or "
                          f"{distributed.ENV_COORDINATOR})", field="--coordinator")
  if c is not None and args.processes > 1:
    raise common.FtmError("starts local processes; a cluster run (--coordinator or "
                          f"{distributed.ENV_COORDINATOR}) starts one process per call",
                          field="--processes")
  if c is None and args.processes == 1:
    return _build(args)
  writes = c is None or c.process_id in (0, None)
  out = Path(args.out)
  if writes:  # the outputs' check before any process starts (process 0 checks again)
    names = ["summary.json"] + ([] if args.no_plot else ["hand_ftm.png"])
    common.prepare_outputs(out, names, args.force)
  timeout = args.timeout or distributed.DEFAULT_TIMEOUT
  clusters = launch.local_clusters(args.processes, timeout) if c is None else [c]
  return launch.supervise(args.argv, clusters, echo=[i == 0 or c is not None
                                                     for i in range(len(clusters))],
                          pin=c is None, out=out if writes else None, label="process")


def _build(args) -> int:
  """The map build of one process (the only one, or one of a multi-process run)."""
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
  import jax
  rank, size = jax.process_index(), jax.process_count()
  writer = rank == 0
  transaction = common.prepare_outputs(out, outputs, args.force) if writer else None

  from ftm_jax import compile_cache
  from ftm_jax.io.report import progress_for, summary_table
  from ftm_jax.maps.build import CoverageWarning, build_map

  devices = jax.devices() if size > 1 else None
  where = f"device {jax.default_backend()}" if size == 1 else (
      f"{len(devices)} {jax.default_backend()} devices in {size} processes")
  print(f"ftm-jax map: hand '{hand.name}' ({hand.source}), fingers {names}, voxel "
        f"{args.voxel_size * 1000:g} mm, method {args.method}, candidates "
        f"{_candidates_text(args)}, {where}", flush=True)
  staging = common.transaction(transaction) if writer else contextlib.nullcontext()
  with staging as staged:
    # every process must compile the same program: no progress callback in a multi-process run
    bar, shown = progress_for("  building", quiet=args.quiet or size > 1,
                              cached=compile_cache.active())
    t0 = time.perf_counter()
    with warnings.catch_warnings(), shown:  # thin coverage is reported below the summary table
      warnings.simplefilter("ignore", CoverageWarning)
      maps = build_map(hand, names, voxel_size=args.voxel_size, candidates=args.candidates,
                       method=args.method, key=common.seed_key(args.seed),
                       chunk_size=args.chunk_size, model=args.model, gravity=args.gravity,
                       progress=bar, refine=args.refine, devices=devices,
                       prune={"auto": None, "on": True, "off": False}[args.prune])
    wall = time.perf_counter() - t0
    if not writer:
      print(f"process {rank} of {size}: done in {wall:.1f} s (process 0 writes the outputs)")
      return 0
    rows = []
    for n, m in maps.items():
      m.save(staged.stage(f"{n}.npz"), overwrite=True)
      rows.append(m.summary())
    meta = next(iter(maps.values())).metadata
    summary = {"hand": hand.name, "spec": str(hand.source), "voxel_size_m": args.voxel_size,
               "method": args.method, "candidates": args.candidates, "seed": args.seed,
               "device": jax.default_backend(), "processes": size,
               "devices": 1 if devices is None else len(devices),
               "pruned": meta["pruned"], "compile_seconds": meta["compile_seconds"],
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

