"""``python -m benchmarks <name>|all [options]``; ``python -m benchmarks table [--readme README.md]``."""

from __future__ import annotations

import argparse
import importlib
import sys
import time

from benchmarks import SUBBENCHMARKS


def _common_arguments(p: argparse.ArgumentParser) -> None:
  p.add_argument("--quick", action="store_true",
                 help="small sizes and 1-2 repeats, all cases in one process per dtype (smoke test)")
  p.add_argument("--device", default=None,
                 help="device tag of the result file name (default: jax.default_backend())")
  p.add_argument("--repeats", type=int, default=None, help="timed repeats per case")
  p.add_argument("--max-seconds", type=float, default=None,
                 help="stop repeating a case after this long (at least 3 repeats)")
  p.add_argument("--seed", type=int, default=0, help="seed of the random inputs")
  p.add_argument("--wait-idle", type=float, default=0.0, metavar="SECONDS",
                 help="before each case, wait up to this long for the host's 1-min load average "
                      "to fall below its core count (shared machines)")
  p.add_argument("--no-isolate", action="store_true",
                 help="run all cases of a dtype in one process (peak memory then not per case)")


def build_parser() -> argparse.ArgumentParser:
  parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
  sub = parser.add_subparsers(dest="name", required=True)
  for name, modname in SUBBENCHMARKS.items():
    mod = importlib.import_module(modname)
    p = sub.add_parser(name, help=(mod.__doc__ or "").strip().splitlines()[0])
    _common_arguments(p)
    mod.add_arguments(p)
  p = sub.add_parser("all", help="every sub-benchmark with its default sizes")
  _common_arguments(p)
  p = sub.add_parser("table", help="Markdown table of benchmarks/results/*.json")
  p.add_argument("--results", default=None, help="results folder (default benchmarks/results)")
  p.add_argument("--readme", default=None,
                 help="replace the text between the bench-table markers of this file")
  return parser


def main(argv: list[str] | None = None) -> int:
  parser = build_parser()
  args = parser.parse_args(argv)
  if args.name == "table":
    from benchmarks import make_table
    return make_table.main((["--results", args.results] if args.results else [])
                           + (["--readme", args.readme] if args.readme else []))
  names = list(SUBBENCHMARKS) if args.name == "all" else [args.name]
  status = 0
  for name in names:
    mod = importlib.import_module(SUBBENCHMARKS[name])
    if args.name == "all":  # fill in this sub-benchmark's own defaults
      sub_parser = argparse.ArgumentParser()
      _common_arguments(sub_parser)
      mod.add_arguments(sub_parser)
      sub_args = sub_parser.parse_args([])
      for k, v in vars(args).items():
        if k != "name":
          setattr(sub_args, k, v)
    else:
      sub_args = args
    from benchmarks import common
    common.WAIT_IDLE_S = getattr(sub_args, "wait_idle", 0.0) or 0.0
    common.RUN_SOURCE = common.source_info()
    t0 = time.perf_counter()
    print(f"[benchmarks] {name}", flush=True)
    try:
      written = mod.main(sub_args)
    except Exception as e:  # go on with the next sub-benchmark
      print(f"[benchmarks] {name} failed: {e!r}", file=sys.stderr, flush=True)
      status = 1
      continue
    print(f"[benchmarks] {name} done in {time.perf_counter() - t0:.1f} s: "
          + ", ".join(str(w) for w in written), flush=True)
  return status


if __name__ == "__main__":
  sys.exit(main())
