"""The ``ftm-jax`` command line.

    ftm-jax map   [--hand SPEC] [--finger a,b] [--voxel-size M] [--candidates N] [--refine K]
                  [--out DIR]                               (ftm_jax.cli.map)
    ftm-jax plot  MAP_OR_DIR --out FIG.png                  (ftm_jax.cli.plot)
    ftm-jax pose  MAP X Y Z [--hand SPEC] [--json]          (ftm_jax.cli.pose)
    ftm-jax grasp [--object sphere --radius R --fingers a,b,c] [--maps DIR] [--pso]
                                                            (ftm_jax.cli.grasp)
    ftm-jax view  MAPS... -o maps.html [--lod L] [--hand SPEC | --no-hand]
                                                            (ftm_jax.cli.view)
    ftm-jax compare A B -o report.html [--labels A,B]       (ftm_jax.cli.compare)

Errors in what the user gave (a spec, a file, an argument) print one ``error:`` line naming the file,
the finger and the field, and exit with status 2, without a traceback. Nothing existing is overwritten
unless ``--force`` is given. Each command imports what it computes with (JAX, MuJoCo, plotly) only
when it runs, so ``--help`` answers at once; ``view`` and ``compare`` say what to install when
plotly is missing.
"""

from __future__ import annotations

import argparse
import sys

from ftm_jax.cli import compare, grasp, pose
from ftm_jax.cli import map as map_command
from ftm_jax.cli import plot as plot_command
from ftm_jax.cli import view as view_command
from ftm_jax.cli.common import EXIT_USAGE
from ftm_jax.errors import FtmError

COMMANDS = (map_command, plot_command, pose, grasp, view_command, compare)


def build_parser() -> argparse.ArgumentParser:
  """The parser of every subcommand."""
  p = argparse.ArgumentParser(prog="ftm-jax", description="Fingertip Manipulability maps of "
                              "tendon-driven hands (Li et al., RA-L 2024).")
  sub = p.add_subparsers(dest="command", required=True)
  for command in COMMANDS:
    command.add_parser(sub)
  return p


def main(argv=None) -> int:
  """Run ``ftm-jax`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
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
