"""Property-based fuzzing of map files: a damaged .npz loads as a consistent FtmMap or FtmError.

One small map (``tiny_maps['index']``, tests/conftest.py: numpy only, no build) is saved once; each
example damages a copy of its bytes (truncation at a random length, random bit flips) or rewrites
its members (an array deleted, replaced by one of another shape, dtype or with NaN, an extra member,
the JSON metadata cut, garbled, or given keys of the wrong type). ``load_map`` must either raise
:class:`ftm_jax.FtmError` naming the file or return a map whose arrays agree with its grid, joints
and directions, are finite and of the dtypes a saved map has. Never another exception.
"""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ftm_jax.errors import FtmError
from ftm_jax.maps.ftm_map import ARRAYS, FtmMap, load_map

FUZZ = settings(max_examples=150, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.fixture(scope="module")
def original(tmp_path_factory, tiny_maps):
  d = tmp_path_factory.mktemp("mapfuzz")
  path = tiny_maps["index"].save(d / "index.npz")
  data = path.read_bytes()
  with np.load(path) as z:
    members = {k: z[k] for k in z.files}
  return {"path": d / "fuzzed.npz", "bytes": data, "members": members}


def assert_consistent(m: FtmMap):
  """What every loaded map must satisfy (what the pose lookup, plots and grasp search rely on)."""
  shape = m.shape
  assert len(shape) == 3 and all(n > 0 for n in shape)
  assert np.all(np.isfinite(m.origin)) and m.origin.shape == (3,)
  assert np.isfinite(m.voxel_size) and m.voxel_size > 0
  r, j = len(m.weights), len(m.joint_names)
  assert r >= 1 and j >= 1 and all(isinstance(n, str) for n in m.joint_names)
  assert m.directions.shape == (r, 3) and m.weights.shape == (r,)
  assert m.q.shape == shape + (j,) and m.peak_forces.shape == shape + (r,)
  assert m.reachable.dtype == bool and m.counts.dtype.kind in "iu"
  for name in ARRAYS:
    a = getattr(m, name)
    assert a.shape[:3] == shape, name
    assert a.dtype.kind in "biuf", name
    if a.dtype.kind == "f":
      assert np.all(np.isfinite(a)), name
  assert isinstance(m.finger, str) and np.isfinite(m.r_max)
  m.summary()  # reads the metadata's candidates / seconds


def check(path):
  try:
    m = load_map(path)
  except FtmError as e:
    assert str(path) in str(e), f"the error must name the file: {e}"
    return "error"
  assert_consistent(m)
  return "map"


@FUZZ
@given(data=st.data())
def test_truncated_or_bit_flipped_files(original, data):
  raw = bytearray(original["bytes"])
  if data.draw(st.booleans(), label="truncate"):
    raw = raw[:data.draw(st.integers(0, len(raw) - 1), label="length")]
  else:
    for _ in range(data.draw(st.integers(1, 8), label="flips")):
      i = data.draw(st.integers(0, len(raw) - 1), label="byte")
      raw[i] ^= 1 << data.draw(st.integers(0, 7), label="bit")
  original["path"].write_bytes(bytes(raw))
  check(original["path"])


ARRAY_VALUES = st.one_of(
    st.builds(lambda shape, dt: np.zeros(shape, dt),
              st.lists(st.integers(0, 5), max_size=5).map(tuple),
              st.sampled_from([np.float32, np.float64, np.int32, np.int8, np.bool_, np.complex64,
                               "U3"])),
    st.just(np.array(np.nan)), st.just(np.array([np.inf, 1.0])), st.just(np.array("text")),
)


def _json_value():
  return st.recursive(st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                                st.floats(allow_nan=True), st.text(max_size=5)),
                      lambda inner: st.lists(inner, max_size=4) |
                      st.dictionaries(st.text(max_size=4), inner, max_size=3), max_leaves=8)


@st.composite
def rewritten(draw, members):
  """A copy of the members with 1 to 3 changes."""
  out = dict(members)
  meta = json.loads(str(out["metadata"]))
  for _ in range(draw(st.integers(1, 3))):
    op = draw(st.sampled_from(["delete", "replace", "reshape", "nan", "extra", "meta_key",
                               "meta_delete", "meta_text", "meta_type"]))
    name = draw(st.sampled_from(sorted(k for k in out if k != "metadata") or ["fi"]))
    if op == "delete" and name in out:
      del out[name]
    elif op == "replace":
      out[name] = draw(ARRAY_VALUES)
    elif op == "reshape" and name in out and out[name].size:
      out[name] = out[name].reshape(-1)
    elif op == "nan" and name in out and out[name].dtype.kind == "f" and out[name].size:
      a = out[name].copy()
      a.flat[draw(st.integers(0, a.size - 1))] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
      out[name] = a
    elif op == "extra":
      out[draw(st.text("abcxyz_", min_size=1, max_size=6))] = draw(ARRAY_VALUES)
    elif op == "meta_key":
      meta[draw(st.sampled_from(sorted(meta)))] = draw(_json_value())
    elif op == "meta_delete" and meta:
      del meta[draw(st.sampled_from(sorted(meta)))]
    elif op == "meta_type":
      meta = draw(_json_value())
    if op == "meta_text":
      text = json.dumps(meta) if isinstance(meta, (dict, list)) else "{}"
      cut = draw(st.integers(0, len(text)))
      out["metadata"] = np.asarray(text[:cut] + draw(st.text(max_size=3)))
    else:
      out["metadata"] = np.asarray(json.dumps(meta))
  return out


@FUZZ
@given(data=st.data())
def test_rewritten_members(original, data):
  members = data.draw(rewritten(original["members"]))
  buf = io.BytesIO()
  np.savez_compressed(buf, **members)
  original["path"].write_bytes(buf.getvalue())
  check(original["path"])


def test_the_original_loads(original, tmp_path):
  """Control: undamaged, the file loads and is consistent (so the errors above come from damage)."""
  p = tmp_path / "ok.npz"
  p.write_bytes(original["bytes"])
  assert check(p) == "map"
