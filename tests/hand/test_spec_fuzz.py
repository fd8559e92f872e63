"""Property-based fuzzing of hand specs: mutated valid specs either load or raise FtmError.

The bases are the real specs (assets/mjcf/shadow_hand.toml and assets/examples/*.toml; the
Menagerie ones only where ../shared holds their MJCF), read once with tomllib; their ``mjcf`` is
made absolute so a mutated copy can live anywhere. A mutation deletes a key or a table, adds an
unknown or a known key, replaces a value by another type (None, a bool, a number, NaN or inf, a
string, a list, a table), turns a number into its string, wraps a value in a list or unwraps one.
``parse_spec`` then ``hand_from_spec`` must return a spec / Hand or raise
:class:`ftm_jax.FtmError`, never another exception; targeted properties check that a number written
as a string, a bool, NaN or inf is refused naming the file, the finger and the field the user
wrote.

MuJoCo compiles each MJCF once: ``compile_mjcf`` is replaced by a lookup of the model compiled for
that file (the mutations never touch the XML).
"""

from __future__ import annotations

import copy
import functools
import math
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ftm_jax.errors import FtmError
from ftm_jax.hand import model
from ftm_jax.hand.spec_file import FINGER_KEYS, HandSpecFile, parse_spec
from hand_testlib import BUNDLED_SPEC, MENAGERIE_XML, REPO

EXAMPLES = sorted((REPO / "assets" / "examples").glob("*.toml"))
FUZZ = settings(max_examples=80, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


def _base(path: Path) -> dict | None:
  raw = tomllib.loads(path.read_text(encoding="utf-8"))
  mjcf = (path.parent / raw["mjcf"]).resolve()
  if not mjcf.is_file():
    return None
  raw["mjcf"] = str(mjcf)
  return raw


BASES = {p.name: b for p in [BUNDLED_SPEC] + EXAMPLES if (b := _base(p)) is not None}


@pytest.fixture(scope="module")
def spec_path(tmp_path_factory):
  """A file the parsed specs name (hand_from_spec reads its text into Hand.spec_text)."""
  p = tmp_path_factory.mktemp("fuzz") / "fuzzed.toml"
  p.write_text("# a fuzzed spec\n", encoding="utf-8")
  return p


@pytest.fixture(scope="module")
def compile_once():
  """``compile_mjcf`` -> the model compiled once per MJCF file (mesh check included)."""
  real = model.compile_mjcf
  cached = functools.lru_cache(maxsize=None)(lambda mjcf: real(mjcf))
  mp = pytest.MonkeyPatch()
  mp.setattr(model, "compile_mjcf", lambda mjcf, spec_path=None: cached(str(mjcf)))
  yield
  mp.undo()


def paths(node, prefix=()):
  """Every (key or index) path into a TOML document, tables and lists included."""
  out = []
  items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) \
      else ()
  for k, v in items:
    out.append(prefix + (k,))
    out.extend(paths(v, prefix + (k,)))
  return out


def numeric_leaves(doc):
  return [p for p in paths(doc) if _is_number(_get(doc, p))]


def _is_number(v):
  return isinstance(v, (int, float)) and not isinstance(v, bool)


def _get(doc, path):
  for k in path:
    doc = doc[k]
  return doc


VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(-10**20, 10**20),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=6),
    st.sampled_from(["C4", "C5", "paper", "tendon", "torque", "actuators", "ff_tip", "FFJ4"]),
    st.lists(st.floats(-2, 2), max_size=5),
    st.lists(st.sampled_from([0, 1, -1, "x", True]), max_size=4),
    st.lists(st.lists(st.integers(-2, 2), max_size=5), max_size=5),
    st.dictionaries(st.sampled_from(["site", "body", "offset", "rings", "azimuths", "A", "b", "x"]),
                    st.one_of(st.integers(-3, 40), st.text(max_size=4),
                              st.lists(st.floats(-1, 1), max_size=4)), max_size=3))


@st.composite
def mutated(draw):
  """(base name, mutated document, the mutations) with 1 to 3 mutations."""
  name = draw(st.sampled_from(sorted(BASES)))
  doc = copy.deepcopy(BASES[name])
  done = []
  for _ in range(draw(st.integers(1, 3))):
    ps = paths(doc)
    if not ps:
      break
    path = draw(st.sampled_from(ps))
    parent, key = _get(doc, path[:-1]), path[-1]
    op = draw(st.sampled_from(["delete", "replace", "stringify", "wrap", "unwrap", "add_key"]))
    value = parent[key]
    if op == "delete":
      del parent[key]
    elif op == "replace":
      parent[key] = draw(VALUES)
    elif op == "stringify":
      parent[key] = str(value)
    elif op == "wrap":
      parent[key] = [value]
    elif op == "unwrap" and isinstance(value, list) and value:
      parent[key] = value[0]
    elif op == "add_key" and isinstance(value, dict):
      key = draw(st.sampled_from(sorted(FINGER_KEYS) + ["extra", "offset", "rings"]))
      value[key] = draw(VALUES)
    done.append((op, path))
  return name, doc, done


@FUZZ
@given(case=mutated())
def test_mutated_specs_load_or_raise_ftm_error(spec_path, compile_once, case):
  name, doc, done = case
  try:
    spec = parse_spec(doc, spec_path)
  except FtmError as e:
    assert e.source is not None and Path(e.source).name == spec_path.name, (str(e), done)
    return
  assert isinstance(spec, HandSpecFile)
  try:
    hand = model.hand_from_spec(spec)
  except FtmError as e:
    assert e.source is not None, (str(e), done)
    return
  assert set(hand.fingers) == set(spec.fingers)
  for f in hand.fingers.values():
    assert f.spec.f_min.shape == f.spec.f_max.shape == (f.spec.num_tendons,)


def expected_field(path) -> str:
  """The field an error about the value at ``path`` must name: the user's key."""
  keys = [k for k in path if isinstance(k, str)]
  if keys[0] == "fingers":
    keys = keys[2:]
  elif keys[0] == "defaults":
    keys = keys[1:]
  elif keys[0] == "frame":
    return "frame." + keys[1]
  if keys[0] == "tip":
    return "tip." + keys[1]
  return keys[0]


def expected_finger(doc, path):
  if path[0] == "fingers":
    return path[1]
  if path[0] == "defaults":  # merged into every finger: the first one is checked first
    return next(iter(doc["fingers"]))
  return None


@st.composite
def bad_number(draw):
  """(base, document, path) with one number replaced by its string, a bool, NaN or +-inf."""
  name = draw(st.sampled_from(sorted(BASES)))
  doc = copy.deepcopy(BASES[name])
  path = draw(st.sampled_from(numeric_leaves(doc)))
  old = _get(doc, path)
  new = draw(st.sampled_from([str(old), f"{old!r}", True, False, math.nan, math.inf, -math.inf]))
  _get(doc, path[:-1])[path[-1]] = new
  return name, doc, path, new


@settings(max_examples=60, deadline=None, derandomize=True)
@given(case=bad_number())
def test_a_bad_number_is_refused_naming_file_finger_and_field(spec_path, compile_once, case):
  """Strings (``torque_max = ["0.5", ...]``, ``f_min = "0.5"``) and bools used to be accepted as
  numbers; every numeric value of a spec must be a number, finite, and an error names where."""
  name, doc, path, new = case
  if path == ("schema",):
    with pytest.raises(FtmError) as e:
      parse_spec(doc, spec_path)
    assert e.value.field == "schema"
    return
  with pytest.raises(FtmError) as e:
    model.hand_from_spec(parse_spec(doc, spec_path))
  err = e.value
  assert Path(err.source).name == spec_path.name, str(err)
  assert err.field == expected_field(path), (path, str(err))
  assert err.finger == expected_finger(doc, path), (path, str(err))
  if isinstance(new, str):
    assert "string" in str(err) or "number" in str(err), str(err)


@pytest.mark.skipif(not MENAGERIE_XML.is_file(), reason="needs ../shared (the Menagerie fixture)")
def test_torque_limits_as_strings_name_the_torque_field(spec_path, compile_once):
  """The reported case: ``torque_max = ["0.5", ...]`` on a torque-driven finger."""
  doc = copy.deepcopy(BASES["menagerie_torque.toml"])
  finger = doc["fingers"]["index"]
  del doc["defaults"]["torque_from"]
  finger["torque_min"] = [-0.5] * 4
  finger["torque_max"] = ["0.5"] * 4
  for f in list(doc["fingers"]):
    if f != "index":
      del doc["fingers"][f]
  with pytest.raises(FtmError) as e:
    parse_spec(doc, spec_path)
  assert e.value.field == "torque_max" and e.value.finger == "index"
  assert "string" in str(e.value) and "'0.5'" in str(e.value)
