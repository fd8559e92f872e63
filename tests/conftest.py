"""Shared fixtures.

``x64`` runs one test in float64 without leaking ``jax_enable_x64`` into the others. The session
fixtures below build the bundled hand and one small whole-hand map once, so every test module that
needs a map shares one compiled program (a map program takes ~15-30 s to compile on a 2-core CPU).
``toy_maps`` makes small maps directly, without a build, for tests of what draws or reads maps.
"""

import jax
import numpy as np
import pytest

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
