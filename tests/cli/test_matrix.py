"""Every subcommand x every kind of bad argument: exit status 0 for help, 2 with exactly one
``error:`` line on stderr for an error, never a traceback, and never a computation started on a bad
value.

The subcommands and their arguments are read from the parser (``ftm_jax.cli.build_parser``), so a
new subcommand or option is covered by the generic cases at once; the tables below (a valid command
line per subcommand, the legal values of each numeric option) must name it, or
``test_tables_cover_the_parser`` fails.

Nothing heavy runs: the maps are ``make_tiny_map`` files (numpy only), ``load_hand`` is memoised,
and every compute entry point (map build, grasp search, pose lookup, the pictures, and the program
cache that every compiled program goes through) is replaced by a stub raising :class:`Started`. A
value the command accepts therefore ends in ``Started`` (proving that all validation came first); a
bad one must end in status 2 before any stub is reached.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import io
from pathlib import Path

import pytest

from ftm_jax import cli
from ftm_jax.cli import common

#: Values tried for every numeric option.
PROBES = ("0", "-1", "nan", "inf", "1e30", "1.5")


class Started(Exception):
  """A compute entry point was reached: the arguments passed validation."""


#: Compute entry points replaced by a stub: (module, attribute).
COMPUTE = [("ftm_jax.maps.build", "build_map"), ("ftm_jax.maps", "build_map"),
           ("ftm_jax.grasp.search", "optimize_grasp"), ("ftm_jax.maps.pose", "best_pose"),
           ("ftm_jax.io.plots", "slice_figure"), ("ftm_jax.io.plots", "hand_figure"),
           ("ftm_jax.cache", "program"), ("ftm_jax.cache", "compiled"),
           ("ftm_jax.io.view", "view"), ("ftm_jax.io.compare", "report"),
           ("ftm_jax.hand.discover", "discover"), ("ftm_jax.hand.actuation", "format_report"),
           ("ftm_jax.cli.launch", "supervise")]


def subcommands() -> dict[str, argparse.ArgumentParser]:
  parser = cli.build_parser()
  (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
  return dict(sub.choices)


SUBCOMMANDS = subcommands()


def actions(command):
  return [a for a in SUBCOMMANDS[command]._actions if not isinstance(a, argparse._HelpAction)]


def is_numeric(a) -> bool:
  return getattr(a.type, "numeric", False) or a.type in (int, float)


def name_of(a) -> str:
  """How the error line names the argument: its long option, or its metavar."""
  return a.option_strings[-1] if a.option_strings else a.metavar


#: A valid command line per subcommand: positionals by dest, then option tokens. ``{maps}`` is a
#: directory of tiny maps (thumb, index, middle), ``{map}`` the index map, ``{out}`` a fresh path.
BASELINES = {
    "map": ({}, ["--finger", "index", "--out", "{out}", "--quiet", "--no-plot"]),
    "plot": ({"map": "{map}"}, ["--out", "{out}/fig.png"]),
    "pose": ({"map": "{map}", "x": "0.07", "y": "0", "z": "-0.05"}, []),
    "grasp": ({}, ["--maps", "{maps}", "--out", "{out}", "--quiet", "--no-plot"]),
    "view": ({"maps": "{maps}"}, ["--out", "{out}/maps.html"]),
    "init": ({"model": "{model}"}, ["--out", "{out}/hand.toml"]),
    "inspect": ({"hand": "shadow"}, []),
    "compare": ({"a": "{maps}", "b": "{map}"}, ["--out", "{out}/report.html"]),
}
#: Options probed on another command line (grasp's map-building options need no --maps).
BASELINE_FOR = {("grasp", "voxel_size"): ({}, ["--out", "{out}", "--quiet", "--no-plot"]),
                ("grasp", "candidates"): ({}, ["--out", "{out}", "--quiet", "--no-plot"]),
                # a cluster's count and id mean something only with a coordinator
                ("map", "num_processes"): ({}, BASELINES["map"][1] + [
                    "--coordinator", "127.0.0.1:1", "--process-id", "0"]),
                ("map", "process_id"): ({}, BASELINES["map"][1] + [
                    "--coordinator", "127.0.0.1:1", "--num-processes", "2"])}
#: Numeric option -> (a typical good value, the PROBES it accepts). Every other probe must fail.
LEGAL = {
    ("map", "voxel_size"): ("0.004", set()),  # 1.5 and 1e30 m are wider than any finger's reach
    ("map", "candidates"): ("4096", set()),
    ("map", "seed"): ("7", {"0", "-1", "1e30"}),  # any whole number
    ("map", "chunk_size"): ("1024", set()),
    ("map", "refine"): ("8", {"0"}),
    ("map", "processes"): ("2", set()),
    ("map", "num_processes"): ("2", set()),
    ("map", "process_id"): ("1", {"0"}),
    ("map", "timeout"): ("30", set()),
    ("plot", "axis"): ("1", {"0"}),
    ("plot", "index"): ("1", {"0"}),  # 1e30 is off the tiny map's grid
    ("pose", "x"): ("0.05", {"0", "-1", "1e30", "1.5"}),  # a far target is "unreachable", not bad
    ("pose", "y"): ("0.01", {"0", "-1", "1e30", "1.5"}),
    ("pose", "z"): ("-0.04", {"0", "-1", "1e30", "1.5"}),
    ("pose", "iterations"): ("64", {"0"}),
    ("grasp", "radius"): ("0.03", set()),  # 1.5 m: no two fingertips get 3 m apart
    ("grasp", "voxel_size"): ("0.004", set()),
    ("grasp", "candidates"): ("4096", set()),
    ("grasp", "seed"): ("3", {"0", "-1", "1e30"}),
    ("grasp", "starts"): ("16", set()),
    ("grasp", "steps"): ("50", {"0"}),
}


@pytest.fixture(scope="module")
def env(tmp_path_factory, tiny_maps):
  """The saved tiny maps (a directory of three, the index map alone) and a regular file."""
  root = tmp_path_factory.mktemp("matrix")
  maps = root / "maps"
  for n, m in tiny_maps.items():
    m.save(maps / f"{n}.npz")
  single = root / "index.npz"
  tiny_maps["index"].save(single)
  model = root / "hand.xml"
  model.write_text("<mujoco/>")
  regular = root / "regular_file"
  regular.write_text("a file, not a directory\n")
  return {"maps": maps, "map": single, "file": regular, "root": root, "model": model}


@pytest.fixture
def stubs(monkeypatch, env, tmp_path):
  """Compute stubs, a memoised load_hand, and a scratch working directory."""
  from ftm_jax.hand import model

  import importlib

  def stop(name, real):
    @functools.wraps(real)  # the same signature (the grasp command reads its defaults)
    def stub(*args, **kwargs):
      raise Started(name)
    return stub

  for mod, attr in COMPUTE:
    real = getattr(importlib.import_module(mod), attr)
    monkeypatch.setattr(f"{mod}.{attr}", stop(f"{mod}.{attr}", real))
  monkeypatch.setattr(model, "load_hand", _memo_load(model.load_hand))
  monkeypatch.chdir(tmp_path)  # the default --out (out/map, out/grasp) lands here
  return tmp_path


@functools.lru_cache(maxsize=None)
def _cached(real, key):
  return real(key)


def _memo_load(real):
  real = getattr(real, "__wrapped__", real)

  def load(name_or_path="shadow"):
    return _cached(real, str(name_or_path))
  load.__wrapped__ = real
  return load


class Outcome:
  def __init__(self, rc, out, err, started):
    self.rc, self.out, self.err, self.started = rc, out, err, started

  def __repr__(self):
    return f"Outcome(rc={self.rc}, started={self.started}, err={self.err!r})"


def run(argv) -> Outcome:
  out, err = io.StringIO(), io.StringIO()
  started = None
  with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
    try:
      rc = cli.main([str(a) for a in argv])
    except Started as e:
      rc, started = None, str(e)
  return Outcome(rc, out.getvalue(), err.getvalue(), started)


def assert_error(o: Outcome, *words):
  assert o.started is None, f"a computation started: {o}"
  assert o.rc == common.EXIT_USAGE, o
  lines = o.err.splitlines()
  assert len(lines) == 1 and lines[0].startswith("error: "), f"want one 'error:' line: {o.err!r}"
  assert "Traceback" not in o.err
  for w in words:
    assert str(w) in lines[0], f"the error should mention {w!r}: {lines[0]}"


def assert_started(o: Outcome):
  assert o.started is not None, f"a valid command line must reach the computation: {o}"
  assert o.err == "", f"nothing on stderr for a valid command line: {o.err!r}"


def command_line(command, env, out, baseline=None, set_value=None, drop=None):
  """``[command, positionals..., options...]`` from the baseline, with one argument's value set
  (``set_value = (action, value)``, appended when the baseline lacks it) or one argument dropped."""
  positionals, options = baseline or BASELINES[command]
  fill = lambda s: s.format(out=out, **{k: v for k, v in env.items()})
  pos = {k: fill(v) for k, v in positionals.items()}
  opts = [fill(t) for t in options]
  if set_value is not None:
    a, value = set_value
    if a.option_strings:
      flag = a.option_strings[-1]
      if flag in opts:
        opts[opts.index(flag) + 1] = value
      else:
        opts += [flag, value]
    else:
      pos[a.dest] = value
  if drop is not None:
    if drop.option_strings:
      k = opts.index(drop.option_strings[-1])
      del opts[k:k + 2]
    else:
      del pos[drop.dest]
  order = [a.dest for a in actions(command) if not a.option_strings]
  return [command] + [pos[d] for d in order if d in pos] + opts


def test_tables_cover_the_parser():
  """Every subcommand has a baseline and every numeric option a row in LEGAL (so a new one is
  probed, not skipped); and each table entry is still an option of the parser."""
  assert len(SUBCOMMANDS) == len(cli.COMMANDS), "one subcommand per module in cli.COMMANDS"
  assert set(BASELINES) == set(SUBCOMMANDS), "a subcommand without a baseline command line"
  numeric = {(c, a.dest) for c in SUBCOMMANDS for a in actions(c) if is_numeric(a)}
  assert numeric == set(LEGAL), f"options without / stale LEGAL rows: {numeric ^ set(LEGAL)}"
  assert len(numeric) >= 17


# --- help, no arguments, the top level --------------------------------------------------------

@pytest.mark.parametrize("command", sorted(SUBCOMMANDS))
@pytest.mark.parametrize("flag", ["--help", "-h"])
def test_help(stubs, command, flag):
  o = run([command, flag])
  assert o.rc == 0 and o.started is None, o
  assert o.out.startswith(f"usage: ftm-jax {command}") and o.err == ""
  for a in actions(command):
    assert name_of(a) in o.out, f"{name_of(a)} missing from the help"


@pytest.mark.parametrize("command", sorted(SUBCOMMANDS))
def test_no_arguments(stubs, command):
  """Commands with required arguments name them; the others start with their defaults (stubbed)
  and create nothing before the computation."""
  required = [name_of(a) for a in actions(command) if a.required]
  o = run([command])
  if required:
    assert_error(o, "required", *required)
  else:
    assert_started(o)
  assert list(stubs.iterdir()) == [], "nothing is written before the computation"


@pytest.mark.parametrize("argv, rc", [([], 2), (["--help"], 0), (["bogus"], 2),
                                      (["map", "--no-such-option"], 2), (["plot", "--axis"], 2)])
def test_top_level(stubs, argv, rc):
  o = run(argv)
  if rc == 0:
    assert o.rc == 0 and o.out.startswith("usage: ftm-jax")
  else:
    assert_error(o)


@pytest.mark.parametrize("command, dest", [(c, a.dest) for c in sorted(SUBCOMMANDS)
                                           for a in actions(c) if a.required])
def test_each_required_argument_missing(stubs, env, command, dest):
  """A required option left out, or the command line cut just before a positional (so that the
  ones before it stay in place): the error names what is missing."""
  a = _action(command, dest)
  if a.option_strings:
    o = run(command_line(command, env, stubs / "out", drop=a))
    assert_error(o, "required", name_of(a))
  else:
    positionals = [p for p in actions(command) if not p.option_strings]
    k = positionals.index(a)
    argv = command_line(command, env, stubs / "out")
    argv = argv[:1 + k] + argv[1 + len(positionals):]
    assert_error(run(argv), "required", *[name_of(p) for p in positionals[k:]])


# --- numbers ------------------------------------------------------------------------------------

NUMERIC = [(c, a.dest) for c in sorted(SUBCOMMANDS) for a in actions(c) if is_numeric(a)]


@pytest.mark.parametrize("command, dest", NUMERIC)
def test_numeric_option_good_value(stubs, env, command, dest):
  (a,) = [a for a in actions(command) if a.dest == dest]
  good, _ = LEGAL[command, dest]
  argv = command_line(command, env, stubs / "out", BASELINE_FOR.get((command, dest)), (a, good))
  assert_started(run(argv))
  assert not (stubs / "out").exists()


@pytest.mark.parametrize("probe", PROBES)
@pytest.mark.parametrize("command, dest", NUMERIC)
def test_numeric_option_probes(stubs, env, command, dest, probe):
  """0, -1, NaN, inf, 1e30, 1.5: accepted only where LEGAL says so; otherwise one line naming the
  option, before anything runs."""
  (a,) = [a for a in actions(command) if a.dest == dest]
  _, legal = LEGAL[command, dest]
  argv = command_line(command, env, stubs / "out", BASELINE_FOR.get((command, dest)), (a, probe))
  o = run(argv)
  if probe in legal:
    assert_started(o)
  else:
    assert_error(o, name_of(a))
  assert not (stubs / "out").exists(), "nothing is written"


def test_whole_numbers_in_digits_beyond_any_bound(stubs, env):
  """10^30 written out in digits (argparse's int() takes it) is refused like 1e30."""
  (a,) = [a for a in actions("map") if a.dest == "candidates"]
  o = run(command_line("map", env, stubs / "out", set_value=(a, "1" + "0" * 30)))
  assert_error(o, "--candidates", "2^32")


# --- paths --------------------------------------------------------------------------------------

def path_actions(kinds):
  out = []
  for c in sorted(SUBCOMMANDS):
    for a in actions(c):
      kind = "hand" if isinstance(a.type, common.HandArg) else getattr(a.type, "kind", None)
      if kind in kinds:
        out.append((c, a.dest))
  return out


def _action(command, dest):
  (a,) = [a for a in actions(command) if a.dest == dest]
  return a


@pytest.mark.parametrize("command, dest", path_actions({"file", "dir", "file_or_dir", "hand"}))
def test_input_path_that_does_not_exist(stubs, env, command, dest):
  a = _action(command, dest)
  missing = env["root"] / "no_such_dir" / "no_such.file"
  o = run(command_line(command, env, stubs / "out", set_value=(a, missing)))
  assert_error(o, name_of(a), missing, "not found")


@pytest.mark.parametrize("command, dest", path_actions({"file", "out_file", "hand"}))
def test_directory_where_a_file_is_expected(stubs, env, command, dest):
  a = _action(command, dest)
  o = run(command_line(command, env, stubs / "out", set_value=(a, env["root"])))
  assert_error(o, name_of(a), env["root"], "is a directory")


@pytest.mark.parametrize("command, dest", path_actions({"dir"}))
def test_file_where_a_directory_is_expected(stubs, env, command, dest):
  a = _action(command, dest)
  o = run(command_line(command, env, stubs / "out", set_value=(a, env["file"])))
  assert_error(o, name_of(a), env["file"], "is a file")


def _unwritable(env):
  """Paths no one, root included, can create: under a regular file, and (Linux) under /proc."""
  out = [env["file"] / "sub"]
  if Path("/proc/self").is_dir():
    out.append(Path("/proc/ftm-jax-matrix/sub"))
  return out


@pytest.mark.parametrize("which", [0, 1])
@pytest.mark.parametrize("command, dest", path_actions({"out_dir", "out_file"}))
def test_output_that_cannot_be_written(stubs, env, command, dest, which):
  a = _action(command, dest)
  paths = _unwritable(env)
  if which >= len(paths):
    pytest.skip("no /proc on this system")
  target = paths[which] / ("fig.png" if a.type.kind == "out_file" else "")
  o = run(command_line(command, env, stubs / "out", set_value=(a, target)))
  assert_error(o, name_of(a), "cannot write")
  assert env["file"].read_text() == "a file, not a directory\n"


@pytest.mark.parametrize("command, dest", path_actions({"out_dir"}))
def test_output_directory_that_is_a_file(stubs, env, command, dest):
  a = _action(command, dest)
  o = run(command_line(command, env, stubs / "out", set_value=(a, env["file"])))
  assert_error(o, name_of(a), "not a directory")


@pytest.mark.parametrize("command, dest", path_actions({"out_dir", "out_file"}))
def test_output_in_new_directories_is_fine_and_not_created_early(stubs, env, command, dest):
  a = _action(command, dest)
  target = stubs / "new" / "deeper" / ("fig.png" if a.type.kind == "out_file" else "out")
  assert_started(run(command_line(command, env, stubs / "out", set_value=(a, target))))
  assert not (stubs / "new").exists()


def test_matrix_is_not_vacuous():
  """The generic cases see the arguments they are about."""
  assert ("pose", "x") in NUMERIC and ("map", "voxel_size") in NUMERIC
  assert ("pose", "map") in path_actions({"file"}) and ("grasp", "maps") in path_actions({"dir"})
  assert ("map", "out") in path_actions({"out_dir"})
  assert ("plot", "out") in path_actions({"out_file"})
  kinds = {"file", "dir", "file_or_dir", "hand", "out_dir", "out_file"}
  assert all(isinstance(_action(c, d).type, (common.PathArg, common.HandArg))
             for c, d in path_actions(kinds))
