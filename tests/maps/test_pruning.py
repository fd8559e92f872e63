"""Exact pruning (ftm_jax.maps.pruning): a map built with pruning is the map built with every
candidate evaluated in full, field for field, while fewer candidates are evaluated in full; in
float64 and with the gravity bias too; bad ``prune`` values are refused."""

import jax
import numpy as np
import pytest

from ftm_jax.errors import FtmError
from ftm_jax.maps import build_map
from ftm_jax.maps.pruning import PruneSettings

from conftest import SMALL_MAP

FIELDS = ("reachable", "q", "fi", "dmi", "jli", "ftm", "radius", "peak_forces", "counts")


def _same(a, b):
  for f in FIELDS:
    np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f"{a.finger}.{f}")
  assert a.r_max == b.r_max
  assert a.metadata["outside_grid"] == b.metadata["outside_grid"]


def test_the_pruned_whole_hand_map_is_the_full_one(shadow, small_maps):
  assert small_maps["thumb"].metadata["pruned"] == list(shadow.fingers)  # the CPU default
  full = build_map(shadow, None, key=jax.random.key(0), prune=False, **SMALL_MAP)
  assert full["thumb"].metadata["pruned"] == []
  for name in shadow.fingers:
    _same(small_maps[name], full[name])
    evaluated = small_maps[name].metadata["evaluated"]
    assert full[name].metadata["evaluated_in_full"] == evaluated
    # the first chunk is evaluated in full (no voxel has a best yet), later ones in part
    assert SMALL_MAP["chunk_size"] < small_maps[name].metadata["evaluated_in_full"] < evaluated


def test_pruned_equals_full_in_float64_with_gravity(shadow, x64):
  kw = dict(voxel_size=0.004, candidates=1 << 14, chunk_size=1 << 11, gravity=True,
            key=jax.random.key(3))
  a = build_map(shadow, "thumb", prune=PruneSettings(force_pairs=3, acc_pairs=2, pieces=4), **kw)
  b = build_map(shadow, "thumb", prune=False, **kw)
  assert a.q.dtype == np.float64
  _same(a, b)
  assert a.metadata["evaluated_in_full"] < b.metadata["evaluated_in_full"]


@pytest.mark.parametrize("bad", ["yes", 1, 0.5])
def test_bad_prune_values_are_refused(shadow, bad):
  with pytest.raises(FtmError, match="prune"):
    build_map(shadow, "index", candidates=64, prune=bad)
