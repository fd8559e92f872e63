"""FtmMap files (save/load, their errors) and queries (trilinear interpolation, jit and grad).

Uses the session ``small_maps`` only (no build of its own).
"""

from __future__ import annotations

import dataclasses
import json
import zipfile

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ftm_jax.errors import FtmError
from ftm_jax.maps import FtmMap, load_map, load_maps, save_maps
from ftm_jax.maps.ftm_map import ARRAYS, QUERY_FIELDS, SCHEMA

FIELDS = ARRAYS + ("directions", "weights")


@pytest.fixture(scope="module")
def index(small_maps) -> FtmMap:
  return small_maps["index"]


N_POINTS = 64  # every query test pads its points to this, so each jitted query compiles once


@pytest.fixture(scope="module")
def q(index):
  """Jitted ``index.query`` on (N_POINTS, 3) points: ``q(points, field="ftm", outside=0.0)``."""
  fns = {}

  def run(points, field="ftm", outside=0.0):
    points = np.asarray(points, np.float32).reshape(-1, 3)
    n = len(points)
    assert n <= N_POINTS
    pad = np.concatenate([points, np.repeat(points[:1], N_POINTS - n, axis=0)])
    if field not in fns:
      fns[field] = jax.jit(lambda p, o: index.query(p, field, outside=o))
    return np.asarray(fns[field](jnp.asarray(pad), jnp.float32(outside)))[:n]
  return run


@pytest.fixture
def saved(index, tmp_path):
  return index.save(tmp_path / "index.npz")


def assert_same_map(a: FtmMap, b: FtmMap):
  for name in FIELDS:
    x, y = getattr(a, name), getattr(b, name)
    assert x.dtype == y.dtype, f"'{name}' dtype {x.dtype} became {y.dtype}"
    assert x.shape == y.shape and np.array_equal(x, y), f"'{name}' changed in the round trip"
  assert a.finger == b.finger and a.joint_names == b.joint_names
  assert np.array_equal(a.origin, b.origin) and a.voxel_size == b.voxel_size
  assert a.r_max == b.r_max and a.shape == b.shape


# --- files ----------------------------------------------------------------------------------------

def test_save_load_round_trip(small_maps, tmp_path):
  for name, m in small_maps.items():
    path = m.save(tmp_path / f"{name}.npz")
    assert path == tmp_path / f"{name}.npz" and path.is_file()
    back = load_map(path)
    assert_same_map(m, back)
    for k, v in m.metadata.items():
      assert k in back.metadata and back.metadata[k] == v, f"metadata '{k}' lost or changed"
    assert set(back.metadata) - set(m.metadata) <= {"units"}, "load adds only the units"
    assert back.metadata["units"]["ftm"] == "N", "the file records units"
    assert back.metadata["hand_spec"] == m.metadata["hand_spec"], "the file records the hand spec"
    assert not list(tmp_path.glob("*.part")), "the temporary file must be renamed into place"
    again = load_map(back.save(tmp_path / f"{name}_again.npz"))
    assert_same_map(m, again)
    assert again.metadata == back.metadata, "a loaded map saves and loads to the same metadata"


def test_save_adds_the_suffix(index, tmp_path):
  assert index.save(tmp_path / "plain") == tmp_path / "plain.npz"
  assert index.save(tmp_path / "a.map") == tmp_path / "a.map.npz"
  assert_same_map(index, load_map(tmp_path / "a.map.npz"))


def test_save_refuses_to_overwrite(index, saved):
  before = saved.read_bytes()
  other = dataclasses.replace(index, ftm=index.ftm * 0.5)
  with pytest.raises(FtmError, match="exists") as e:
    other.save(saved)
  assert str(saved) in str(e.value), "the error names the file"
  assert saved.read_bytes() == before, "a refused save must leave the file untouched"
  other.save(saved, overwrite=True)
  np.testing.assert_array_equal(load_map(saved).ftm, other.ftm, err_msg="overwrite=True replaces")


def test_save_refuses_non_finite(index, tmp_path):
  fi = index.fi.copy()
  fi[tuple(np.argwhere(index.reachable)[0])] = np.nan
  with pytest.raises(FtmError, match="non-finite") as e:
    dataclasses.replace(index, fi=fi).save(tmp_path / "nan.npz")
  assert e.value.field == "fi"
  assert not (tmp_path / "nan.npz").exists()


def _load_error(path) -> FtmError:
  with pytest.raises(FtmError) as e:
    load_map(path)
  assert str(path) in str(e.value), f"the error must name the file: {e.value}"
  return e.value


def test_load_missing_file(tmp_path):
  err = _load_error(tmp_path / "nope.npz")
  assert "not found" in str(err)


def test_load_truncated_file(saved):
  data = saved.read_bytes()
  for frac in (0.0, 0.1, 0.5, 0.9, 0.999):
    saved.write_bytes(data[:int(len(data) * frac)])
    _load_error(saved)


def test_load_damaged_file(saved):
  """Random byte damage inside the compressed members: a bad CRC, or a corrupt deflate stream
  (zlib.error, which load_map once let through as a raw exception)."""
  data = saved.read_bytes()
  rng = np.random.default_rng(0)
  kinds = set()
  for _ in range(150):
    x = bytearray(data)
    i = int(rng.integers(200, len(data) - 3000))
    x[i:i + 16] = rng.integers(0, 256, 16, dtype=np.uint8).tobytes()
    saved.write_bytes(bytes(x))
    try:
      m = load_map(saved)
    except FtmError as e:
      assert str(saved) in str(e)
      kinds.add("crc" if "CRC" in str(e) else "other")
    else:  # damage in a zip header field that nothing checks: must still be a whole map
      assert m.shape == tuple(json.loads(str(np.load(saved)["metadata"]))["shape"])
  assert kinds, "no damage was detected"
  # a corrupt deflate stream for certain (where random damage lands depends on the file's
  # layout, which its metadata's timings change from run to run): the first bytes of the largest
  # compressed member's data set to 0xff, an invalid deflate block type
  saved.write_bytes(data)  # the undamaged file again
  with zipfile.ZipFile(saved) as z:
    info = max((i for i in z.infolist() if i.compress_type == zipfile.ZIP_DEFLATED),
               key=lambda i: i.compress_size)
  x = bytearray(data)
  name_len, extra_len = (int.from_bytes(x[info.header_offset + k:info.header_offset + k + 2],
                                        "little") for k in (26, 28))
  start = info.header_offset + 30 + name_len + extra_len
  x[start:start + 8] = b"\xff" * 8
  saved.write_bytes(bytes(x))
  with pytest.raises(FtmError) as e:
    load_map(saved)
  assert str(saved) in str(e.value) and "CRC" not in str(e.value), str(e.value)




def test_load_text_file_named_npz(tmp_path):
  """A text file is "not an ftm_jax map (.npz) file", never numpy's hint to pass allow_pickle
  (which a user should not follow); so is an empty file."""
  p = tmp_path / "notes.npz"
  p.write_text("this is not a map\n")
  err = _load_error(p)
  assert "not an ftm_jax map (.npz) file" in str(err) and "pickle" not in str(err)
  p.write_bytes(b"")
  err = _load_error(p)
  assert "not an ftm_jax map (.npz) file" in str(err) and "empty" in str(err)


def test_load_a_directory(tmp_path):
  """A directory where a map file is expected says so (it exists: not "not found")."""
  err = _load_error(tmp_path)
  assert "is a directory" in str(err) and "map file" in str(err) and "not found" not in str(err)


def test_load_npz_of_python_objects(tmp_path):
  """An .npz holding a pickled object array: not a map, and no numpy hint to allow pickles."""
  p = tmp_path / "objects.npz"
  np.savez(p, metadata=np.asarray(json.dumps({"schema": SCHEMA})), fi=np.array([{}], dtype=object))
  err = _load_error(p)
  assert "not an ftm_jax map" in str(err) and "allow_pickle" not in str(err)


@pytest.mark.parametrize("key, value", [("shape", [4, 3]), ("shape", [4, 3, 2.5]),
                                        ("shape", "432"), ("voxel_size", -0.004),
                                        ("voxel_size", True), ("origin", [0, 0]),
                                        ("finger", 5), ("joint_names", []), ("r_max", "big"),
                                        ("hand_spec", 3), ("model", "elastic"),
                                        ("gravity", "no")])
def test_load_metadata_of_the_wrong_type(saved, key, value):
  """Metadata fields of the wrong type or value are errors naming the field (they used to raise
  TypeError / ValueError in the loader or later, in pose lookup and plotting)."""
  _rewrite(saved, meta={key: value})
  assert _load_error(saved).field == key


@pytest.mark.parametrize("name, array", [("q", np.zeros((3, 3, 3))), ("reachable", None),
                                         ("counts", None), ("weights", np.ones((3, 3))),
                                         ("directions", np.ones((9, 2))), ("fi", None)])
def test_load_arrays_of_the_wrong_kind(index, saved, name, array):
  """Arrays of the wrong shape, dtype or with NaN are errors naming the array."""
  if array is None:  # the right shape, the wrong content
    a = np.asarray(getattr(index, name))
    array = {"reachable": a.astype(np.float32), "counts": a.astype(np.float32) + 0.5,
             "fi": np.full(a.shape, np.nan, np.float32)}[name]
  _rewrite(saved, replace={name: array})
  assert _load_error(saved).field == name


def test_load_maps_refuses_two_maps_of_one_finger(index, tmp_path):
  index.save(tmp_path / "a.npz")
  index.save(tmp_path / "b.npz")
  with pytest.raises(FtmError, match="two maps of finger 'index'") as e:
    load_maps(tmp_path)
  assert "a.npz" in str(e.value) and "b.npz" in str(e.value)


def _rewrite(path, *, meta=None, drop=(), replace=None):
  with np.load(path) as z:
    data = {k: z[k] for k in z.files}
  if meta is not None:
    m = json.loads(str(data["metadata"]))
    m.update(meta)
    data["metadata"] = np.asarray(json.dumps(m))
  for k in drop:
    del data[k]
  data.update(replace or {})
  with open(path, "wb") as fh:
    np.savez_compressed(fh, **data)


def test_load_other_schema(saved):
  _rewrite(saved, meta={"schema": 999})
  err = _load_error(saved)
  assert err.field == "schema" and "999" in str(err) and str(SCHEMA) in str(err)


def test_load_missing_array(saved):
  _rewrite(saved, drop=("fi",))
  err = _load_error(saved)
  assert err.field == "fi" and "missing" in str(err)


def test_load_no_metadata(saved):
  _rewrite(saved, drop=("metadata",))
  assert _load_error(saved).field == "metadata"


def test_load_wrong_shape(index, saved):
  _rewrite(saved, replace={"ftm": np.zeros((3, 3, 3), np.float32)})
  assert _load_error(saved).field == "ftm"


def test_save_maps_load_maps(small_maps, tmp_path):
  paths = save_maps(small_maps, tmp_path)
  assert sorted(p.name for p in paths) == sorted(f"{n}.npz" for n in small_maps)
  back = load_maps(tmp_path)
  assert set(back) == set(small_maps)
  for n in small_maps:
    assert_same_map(small_maps[n], back[n])
  with pytest.raises(FtmError, match="directory of maps not found"):
    load_maps(tmp_path / "nowhere")
  (tmp_path / "empty").mkdir()
  with pytest.raises(FtmError, match="no .npz"):
    load_maps(tmp_path / "empty")
  with pytest.raises(FtmError, match="expected a directory"):
    load_maps(paths[0])


# --- queries --------------------------------------------------------------------------------------

def _interior(m: FtmMap) -> np.ndarray:
  """Reachable voxels whose 26 neighbours are all reachable."""
  return _with_26(m.reachable, pad=False)


def _with_26(mask, pad):
  """Voxels where ``mask`` holds at the voxel and its 26 neighbours (``pad``: value off the grid)."""
  r = np.pad(mask, 1, constant_values=pad)
  out = np.ones(mask.shape, bool)
  for di in (-1, 0, 1):
    for dj in (-1, 0, 1):
      for dk in (-1, 0, 1):
        out &= r[1 + di:r.shape[0] - 1 + di, 1 + dj:r.shape[1] - 1 + dj, 1 + dk:r.shape[2] - 1 + dk]
  return out


def test_query_at_voxel_centres_returns_the_stored_values(index, q):
  inner = _interior(index)
  assert inner.sum() > 500, "the index map has a solid interior at 4 mm"
  rng = np.random.default_rng(0)
  idx = np.argwhere(inner)
  idx = idx[rng.choice(len(idx), N_POINTS, replace=False)]
  pts = index.origin + index.voxel_size * idx
  for field in QUERY_FIELDS:
    got = q(pts, field)
    want = getattr(index, field)[tuple(idx.T)]
    scale = float(np.abs(getattr(index, field)[index.reachable]).max())
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-5 * scale,
                               err_msg=f"trilinear '{field}' at its nodes must be the node values")
  np.testing.assert_allclose(np.asarray(jax.jit(index.reach)(pts)), 1.0, atol=1e-5)


def test_query_under_jit(index, q):
  """The jitted query (the ``q`` fixture) equals the eager one."""
  pts = _cell_points(index, 8, 1)
  for field in ("ftm", "fi"):
    np.testing.assert_allclose(q(pts, field), np.asarray(index.query(pts, field)), rtol=1e-6)


def test_query_far_away_is_outside(index, q):
  far = np.array([[10.0, 0, 0], [0, -10.0, 0], [0, 0, 10.0], [1e3, 1e3, 1e3], [-0.5, 0.3, -2.0]])
  below = index.origin - 3 * index.voxel_size
  pts = np.concatenate([far, below[None]])
  np.testing.assert_allclose(q(pts), 0.0, atol=0)
  np.testing.assert_allclose(q(pts, "fi", outside=-7.5), -7.5, rtol=1e-6)
  # unreachable voxel centres inside the grid whose 26 neighbours are unreachable too
  dead = _with_26(~index.reachable, pad=True)
  assert dead.sum() > N_POINTS
  c = index.centers()[dead][::max(1, dead.sum() // N_POINTS)][:N_POINTS]
  np.testing.assert_allclose(q(c, "ftm", outside=3.0), 3.0, rtol=1e-6)
  np.testing.assert_allclose(q(c), 0.0, atol=0)


def test_query_batch_shapes_and_bad_field(index):
  inner = np.argwhere(_interior(index))[:6]
  pts = (index.origin + index.voxel_size * inner).reshape(2, 3, 3)
  f = jax.jit(index.query)
  assert f(pts).shape == (2, 3), "(..., 3) points give (...) values"
  assert f(pts[0, 0]).shape == ()
  with pytest.raises(ValueError, match="field"):
    index.query(pts, "peak_forces")


def _cell_points(m: FtmMap, n: int, seed: int):
  """Points strictly inside cells whose 8 corner voxels are all interior (away from cell faces)."""
  inner = _interior(m)
  ok = inner[:-1, :-1, :-1] & inner[1:, :-1, :-1] & inner[:-1, 1:, :-1] & inner[:-1, :-1, 1:] \
      & inner[1:, 1:, :-1] & inner[1:, :-1, 1:] & inner[:-1, 1:, 1:] & inner[1:, 1:, 1:]
  base = np.argwhere(ok)
  rng = np.random.default_rng(seed)
  base = base[rng.choice(len(base), n, replace=False)]
  frac = rng.uniform(0.25, 0.75, (n, 3))
  return m.origin + m.voxel_size * (base + frac)


def test_query_gradient_matches_finite_differences(index, q):
  pts = _cell_points(index, N_POINTS, 0)
  grad = jax.jit(jax.vmap(jax.grad(lambda p: index.query(p))))
  g = np.asarray(grad(jnp.asarray(pts, jnp.float32)))
  assert np.all(np.isfinite(g))
  assert np.abs(g).max() > 0, "FtM varies across the workspace"
  h = 0.1 * index.voxel_size  # stays inside the cell: the field is linear along each axis there
  fd = np.zeros_like(g)
  for ax in range(3):
    e = np.zeros(3)
    e[ax] = h
    fd[:, ax] = (q(pts + e).astype(np.float64) - q(pts - e)) / (2 * h)
  np.testing.assert_allclose(g, fd, rtol=1e-3, atol=1e-4 * np.abs(fd).max(),
                             err_msg="d query / d point must equal central differences in a cell")
  # and it is finite everywhere, also across faces, at the boundary and off the grid
  edge = np.concatenate([index.centers()[index.reachable][:N_POINTS - 2],
                         [[10.0, 0, 0], index.origin - index.voxel_size / 2]])
  assert np.all(np.isfinite(np.asarray(grad(jnp.asarray(edge, jnp.float32)))))


def test_notebook_display(index):
  """``_repr_html_`` is a summary table (the notebook's display), pointing at ``ftm_jax.view``."""
  html = index._repr_html_()
  s = index.summary()
  assert html.startswith("<table>") and html.endswith("</table>")
  assert "ftm_jax.view(m)" in html and f"{index.num_reachable:,} voxels" in html
  for key in ("fi", "dmi", "jli", "ftm"):
    assert f"{s[key][0]:.4g} &ndash; {s[key][1]:.4g}" in html, key
  assert " x ".join(str(n) for n in index.shape) in html and ", ".join(index.joint_names) in html
  assert repr(index) == (f"FtmMap('index', {index.num_reachable} reachable voxels of 4 mm, grid "
                         f"{index.shape})")
  odd = dataclasses.replace(index, finger="<b>x</b>")
  assert "<b>x</b>" not in odd._repr_html_(), "names are escaped"
