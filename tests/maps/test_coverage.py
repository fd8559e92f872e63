"""Coverage of a map's workspace by its candidates: the statistics against counts made by hand, and
the warnings of thin maps (in FtmMap.warnings, as a CoverageWarning, in the CLI's summary table)."""

import jax
import numpy as np
import pytest

from ftm_jax.io.report import summary_table
from ftm_jax.maps import Grid, build_map, coverage
from ftm_jax.maps.build import CoverageWarning


def test_statistics_on_a_hand_counted_grid():
  """A 4 x 1 x 1 grid of 1 m voxels: voxel 0 holds 3 candidates, voxel 1 one, voxels 2 and 3 none.
  A fresh sample of 6 tips lands twice in voxel 0, once in 1, twice in 2 (unreached) and once off the
  grid: missed mass 3/6; of the 3 distinct voxels it reaches, 1 is unreached."""
  grid = Grid(np.zeros(3), 1.0, (4, 1, 1))
  counts = np.array([3, 1, 0, 0]).reshape(4, 1, 1)
  fresh = np.array([[0.1, 0, 0], [-0.2, 0, 0], [1.0, 0.1, 0], [2.2, 0, 0], [1.9, 0, 0.3],
                    [7.0, 0, 0]])
  cov = coverage.coverage(grid, counts > 0, counts, fresh)
  assert cov["candidates_per_voxel"] == {"min": 1, "median": 2.0, "mean": 2.0}
  assert cov["single_candidate_voxels"] == 0.5
  assert cov["singleton_mass"] == pytest.approx(1 / 4)  # one voxel reached once, 4 candidates
  assert cov["fresh_samples"] == 6
  assert cov["missed_mass"] == pytest.approx(3 / 6)
  assert cov["missed_voxels"] == pytest.approx(1 / 3)
  assert cov["fresh_outside_grid"] == pytest.approx(1 / 6)
  text = coverage.warnings(cov)
  assert len(text) == 2 and "33 % of the voxels" in text[0] and "median of 2" in text[1]


def test_a_well_covered_map_warns_of_nothing():
  grid = Grid(np.zeros(3), 1.0, (2, 1, 1))
  counts = np.array([40, 12]).reshape(2, 1, 1)
  cov = coverage.coverage(grid, counts > 0, counts, np.array([[0.0, 0, 0], [1.1, 0, 0]]))
  assert cov["missed_mass"] == 0 and cov["missed_voxels"] == 0
  assert coverage.warnings(cov) == [] and coverage.warnings(None) == []


def test_thin_maps_warn_and_the_warning_reaches_the_summary(small_maps):
  """The shared small maps (4 mm, 2^15 candidates) are thin: a median of a few candidates per
  voxel, and a fresh sample reaches voxels they miss. Their statistics are recorded, the warnings
  are on the maps and in the summary rows the CLI prints."""
  for name, m in small_maps.items():
    cov = m.metadata["coverage"]
    assert cov["fresh_samples"] == 1 << 16
    assert 0 < cov["missed_voxels"] < 0.5 and 0 < cov["missed_mass"] < cov["missed_voxels"]
    assert 1 <= cov["candidates_per_voxel"]["median"] < coverage.CANDIDATES_PER_VOXEL_WARNING
    assert cov["candidates_per_voxel"]["min"] == int(m.counts[m.reachable].min())
    assert m.warnings, name
    row = m.summary()
    assert row["warnings"] == m.warnings and row["missed_voxels"] == cov["missed_voxels"]
  table = summary_table([m.summary() for m in small_maps.values()])
  assert "per voxel" in table.splitlines()[0] and "missed" in table.splitlines()[0]


def test_build_map_issues_a_coverage_warning(shadow, small_settings):
  """The index finger at the shared settings but 2^10 candidates (one chunk of the shared compiled
  program's size is not needed: any count compiles the same loop shape per chunk)."""
  with pytest.warns(CoverageWarning, match="index"):
    m = build_map(shadow, "index", key=jax.random.key(3),
                  **dict(small_settings, candidates=small_settings["chunk_size"]))
  assert m.warnings
