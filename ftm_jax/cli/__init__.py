"""The ``ftm-jax`` command line.

    ftm-jax init  MODEL.xml [-o SPEC.toml]                  (ftm_jax.cli.init)
    ftm-jax inspect HAND [--json]                           (ftm_jax.cli.inspect)
    ftm-jax map   [--hand SPEC] [--finger a,b] [--voxel-size M] [--candidates N] [--refine K]
                  [--out DIR] [--processes N]               (ftm_jax.cli.map, ftm_jax.cli.launch)
    ftm-jax plot  MAP_OR_DIR --out FIG.png                  (ftm_jax.cli.plot)
    ftm-jax pose  MAP X Y Z [--hand SPEC] [--json]          (ftm_jax.cli.pose)
    ftm-jax grasp [--object sphere --radius R --fingers a,b,c] [--maps DIR] [--pso]
                                                            (ftm_jax.cli.grasp)
    ftm-jax view  MAPS... -o maps.html [--lod L] [--hand SPEC | --no-hand]
                                                            (ftm_jax.cli.view)
    ftm-jax compare A B -o report.html [--labels A,B]       (ftm_jax.cli.compare)

Errors in what the user gave (a spec, a file, an argument) print one ``error:`` line naming the file,
the finger and the field or option, and exit with status 2, without a traceback. Every argument and
every output path is checked before any computation starts (:mod:`ftm_jax.cli.common`). Outputs are
written all together or not at all (:class:`ftm_jax.files.Outputs`); nothing existing is overwritten
unless ``--force`` is given; Ctrl-C leaves the output directory as it was and prints one
``interrupted:`` line, status 130. Each command imports what it computes with (JAX, MuJoCo, plotly)
only when it runs, so ``--help`` answers at once; ``view`` and ``compare`` say what to install when
plotly is missing. ``python -m ftm_jax.cli`` is the same command. Every command runs with JAX's
persistent compilation cache on (:mod:`ftm_jax.compile_cache`: ``~/.cache/ftm_jax/xla``, or
``$FTM_JAX_COMPILE_CACHE``; ``FTM_JAX_COMPILE_CACHE=off`` turns it off), so a second call with the
same settings loads its programs instead of compiling them.
"""

from __future__ import annotations

import sys
import warnings

from ftm_jax.cli import compare, grasp, pose
from ftm_jax.cli import init as init_command
from ftm_jax.cli import inspect as inspect_command
from ftm_jax.cli import map as map_command
from ftm_jax.cli import plot as plot_command
from ftm_jax.cli import view as view_command
from ftm_jax.cli.common import EXIT_INTERRUPTED, EXIT_USAGE, Interrupted, Parser
from ftm_jax.errors import FtmError

COMMANDS = (init_command, inspect_command, map_command, plot_command, pose, grasp, view_command,
            compare)


def build_parser() -> Parser:
  """The parser of every subcommand (usage errors print one line, status 2).

  Returns:
    The parser.
  """
  p = Parser(prog="ftm-jax", description="Fingertip Manipulability maps of tendon-driven hands "
             "(Li et al., RA-L 2024).")
  sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
  for command in COMMANDS:
    command.add_parser(sub)
  return p


def error_line(e: FtmError) -> str:
  """The error as one line: a command-line option is called an option (``option --radius``), not a
  field, and line breaks in what the message quotes become spaces.

  Args:
    e: the error.

  Returns:
    The line, without the ``error:`` prefix.
  """
  text = str(e)
  if e.field and e.field.startswith("-"):
    text = text.replace(f"field '{e.field}'", f"option {e.field}", 1)
  return " ".join(text.split())


def _warning_line(message, category, filename, lineno, file=None, line=None) -> None:
  """Show a warning the library raised while a command runs as one ``warning:`` line on stderr
  (its text names the file and the finger), not Python's ``file:line: Category`` form."""
  print(f"warning: {' '.join(str(message).split())}", file=sys.stderr, flush=True)


def main(argv=None) -> int:
  """Run ``ftm-jax`` with ``argv`` (default ``sys.argv[1:]``).

  Args:
    argv: the arguments after the program name.

  Returns:
    The exit status: 0, 1 when ``grasp``'s best grasp fails verification, 2 for bad input (one
    ``error:`` line on stderr), 130 after Ctrl-C (one ``interrupted`` line).
  """
  parser = build_parser()
  try:
    args = parser.parse_args(argv)
  except SystemExit as e:  # --help (0) or a usage error (2, its one line already printed)
    return e.code if isinstance(e.code, int) else EXIT_USAGE
  except KeyboardInterrupt:
    print("interrupted", file=sys.stderr)
    return EXIT_INTERRUPTED
  args.argv = list(sys.argv[1:] if argv is None else argv)  # what several processes each run
  try:
    with warnings.catch_warnings():
      warnings.showwarning = _warning_line
      from ftm_jax import compile_cache  # imports JAX: not for --help
      compile_cache.enable()
      return args.func(args)
  except FtmError as e:
    print(f"error: {error_line(e)}", file=sys.stderr)
    return EXIT_USAGE
  except Interrupted as e:
    print(f"interrupted: {e}", file=sys.stderr)
    return EXIT_INTERRUPTED
  except KeyboardInterrupt:
    print("interrupted", file=sys.stderr)
    return EXIT_INTERRUPTED


if __name__ == "__main__":
  sys.exit(main())
