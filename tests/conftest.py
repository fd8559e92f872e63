"""Shared fixtures.

``x64`` runs one test in float64 without leaking ``jax_enable_x64`` into the others. The session
fixtures below build the bundled hand and one small whole-hand map once, so every test module that
needs a map shares one compiled program (a map program takes ~15-30 s to compile on a 2-core CPU).
``toy_maps`` makes small maps directly, without a build, for tests of what draws or reads maps.
The CLI's persistent compilation cache is off for the suite (``FTM_JAX_COMPILE_CACHE=off``, unless
set): tests must not write into the user's cache; tests/test_compile_cache.py checks it apart.
"""

import os

os.environ.setdefault("FTM_JAX_COMPILE_CACHE", "off")

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

#: Settings of the shared small map: every test that needs "a map" uses exactly these.
SMALL_MAP = dict(voxel_size=0.004, candidates=1 << 15, chunk_size=1 << 13)


@pytest.fixture
def x64():
  """Run the test with 64-bit JAX types; the previous setting is restored afterwards."""
  with jax.enable_x64(True):
    yield


@pytest.fixture(scope="session")
def shadow():
  """The bundled Shadow Hand (its compiled MJX programs are cached on it)."""
  from ftm_jax.hand.model import load_hand
  return load_hand("shadow")


@pytest.fixture(scope="session")
def small_maps(shadow):
  """Whole-hand maps of the bundled hand at 4 mm with 2^15 quasi-random candidates (key 0)."""
  from ftm_jax.maps import build_map
  return build_map(shadow, None, key=jax.random.key(0), **SMALL_MAP)


def make_tiny_map(finger="index", joints=("FFJ4", "FFJ3", "FFJ2", "FFJ1"), *, shape=(4, 3, 2),
                  origin=(0.06, -0.004, -0.05), voxel_size=0.004, seed=0):
  """A small FtmMap made with numpy alone (no build, no compile) of the bundled hand's finger:
  ``shape`` voxels, about half reachable, metrics and counts where reachable and 0 elsewhere, the
  paper's 9 directions about ``[0, 0, -1]``; its metadata records the bundled hand and spec text as
  ``build_map`` does. For tests of files and of the command line, not of the metrics."""
  import numpy as np
  from ftm_jax.hand.model import bundled_spec_path
  from ftm_jax.maps.ftm_map import FtmMap
  from ftm_jax.maps.grid import Grid
  from ftm_jax.metrics import presets
  from ftm_jax.metrics.directions import PAPER_WEIGHTS

  rng = np.random.default_rng(seed)
  reach = rng.random(shape) < 0.5
  reach.flat[0] = True
  f32 = lambda a: np.where(reach.reshape(shape + (1,) * (a.ndim - 3)), a, 0).astype(np.float32)
  fi = f32(rng.uniform(20, 80, shape))
  dmi = f32(rng.uniform(0.1, 1, shape))
  jli = f32(rng.uniform(0.1, 1, shape))
  spec = bundled_spec_path("shadow")
  meta = {"hand": "shadow", "hand_source": str(spec), "hand_spec": spec.read_text(encoding="utf-8"),
          "method": "sample", "candidates": 1000, "evaluated": 1000, "model": "projection",
          "gravity": False, "voxel_size": voxel_size, "dtype": "float32", "seconds": 0.5,
          "compile_seconds": 0.25, "run_seconds": 0.25, "pruned": [], "evaluated_in_full": 1000}
  return FtmMap(finger=finger, joint_names=tuple(joints),
                grid=Grid(origin=np.asarray(origin, np.float64), voxel_size=voxel_size,
                          shape=tuple(shape)),
                reachable=reach, q=f32(rng.uniform(0, 0.3, shape + (len(joints),))), fi=fi,
                dmi=dmi, jli=jli, ftm=(fi * dmi * jli).astype(np.float32),
                radius=f32(rng.uniform(1, 10, shape)),
                peak_forces=f32(rng.uniform(10, 90, shape + (9,))),
                counts=np.where(reach, rng.integers(1, 9, shape), 0).astype(np.int32), r_max=10.0,
                directions=presets.paper_directions(np.array([0.0, 0.0, -1.0])),
                weights=np.asarray(PAPER_WEIGHTS, np.float64), metadata=meta)


#: The bundled hand's joints of the fingers tiny maps are made of.
TINY_JOINTS = {"thumb": ("THJ5", "THJ4", "THJ3", "THJ2", "THJ1"),
               "index": ("FFJ4", "FFJ3", "FFJ2", "FFJ1"),
               "middle": ("MFJ4", "MFJ3", "MFJ2", "MFJ1")}


@pytest.fixture(scope="session")
def tiny_maps():
  """``make_tiny_map`` of the thumb, index and middle fingers (no build)."""
  return {n: make_tiny_map(n, j, seed=k) for k, (n, j) in enumerate(TINY_JOINTS.items())}


def toy_map(finger, joints, centre, *, radius=7, shape=(22, 22, 20), voxel=0.004,
            dtype=np.float32, seed=0, hand="shadow"):
  """A finger map made directly (no build): a ball of ``radius`` voxels around grid index
  ``centre``, smooth FtM/FI/DMI/JLI fields with their peak over the ball's +x side, random peak
  forces and small joint angles. Metadata names the bundled hand, so the CLI draws it."""
  from ftm_jax.maps import FtmMap, Grid
  rng = np.random.default_rng(seed)
  idx = np.indices(shape).transpose(1, 2, 3, 0).astype(np.float64)
  d = idx - np.asarray(centre, np.float64)
  reach = np.linalg.norm(d, axis=-1) <= radius
  bump = np.exp(-np.sum((d - [radius / 2, 0, 0]) ** 2, axis=-1) / (2 * (radius / 2) ** 2))
  z = lambda a: np.where(reach, a, 0).astype(dtype)
  m = len(joints)
  fi = z(40 + 30 * bump + rng.random(shape))
  dmi = z(0.2 + 0.7 * bump)
  jli = z(0.3 + 0.6 * bump)
  q = np.where(reach[..., None], 0.1 + 0.5 * rng.random(shape + (m,)), 0).astype(dtype)
  peaks = np.where(reach[..., None], 20 + 60 * rng.random(shape + (9,)), 0).astype(dtype)
  origin = np.array([-0.04, -0.04, -0.06]) + (0.03 if finger == "thumb" else 0.0)
  return FtmMap(finger=finger, joint_names=tuple(joints),
                grid=Grid(np.round(origin / voxel) * voxel, voxel, shape), reachable=reach, q=q,
                fi=fi, dmi=dmi, jli=jli, ftm=z(fi * dmi * jli), radius=z(dmi * 900.0),
                peak_forces=peaks, counts=reach.astype(np.int32), r_max=900.0,
                directions=np.eye(3)[rng.integers(0, 3, 9)], weights=np.ones(9),
                metadata={"hand": hand, "method": "toy", "candidates": 0, "dtype": str(dtype)})


@pytest.fixture
def toy_maps():
  """``toy_maps(dtype=np.float32)``: the index finger and the thumb as :func:`toy_map`s with the
  bundled hand's joint names (about 1,400 voxels each)."""
  def make(dtype=np.float32, **kw):
    return {"index": toy_map("index", ("FFJ4", "FFJ3", "FFJ2", "FFJ1"), (11, 11, 10), dtype=dtype,
                             seed=1, **kw),
            "thumb": toy_map("thumb", ("THJ5", "THJ4", "THJ3", "THJ2", "THJ1"), (10, 12, 9),
                             dtype=dtype, seed=2, **kw)}
  return make


def pytest_collection_modifyitems(session, config, items):
  """Start the notebooks (tests/notebook_runner.py) in the background when their test is selected,
  so that their kernels compile beside the first tests; the run is closed at the session's end."""
  if any(item.nodeid.startswith("tests/test_notebooks.py::test_notebook_runs") for item in items):
    try:
      import nbclient  # noqa: F401
      import nbformat  # noqa: F401
    except ImportError:  # the notebook tests skip themselves
      return
    import notebook_runner
    run = notebook_runner.Run()
    config.stash[notebook_runner.RUN] = run
    config.add_cleanup(run.close)
