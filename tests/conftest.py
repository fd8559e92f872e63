"""Shared fixtures.

``x64`` runs one test in float64 without leaking ``jax_enable_x64`` into the others. The session
fixtures below build the bundled hand and one small whole-hand map once, so every test module that
needs a map shares one compiled program (a map program takes ~15-30 s to compile on a 2-core CPU).
"""

import jax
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
