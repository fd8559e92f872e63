"""Shared fixtures of the design tests: one small index-finger problem, compiled once.

Every test here uses the same grid, candidate count and key (``design_setup``), so the session
compiles one map program (``build_map`` for the index finger alone), one score program (value and
gradient) and one refinement program. The grid is sized from MuJoCo's C kinematics (no JAX program
to compile for it).
"""

import jax
import pytest

from design_setup import CANDIDATES, FINGER, VOXEL, tip_bounds


@pytest.fixture(scope="session")
def problem(shadow):
  """(hand, grid, settings) of the small index-finger design problem (float32)."""
  from ftm_jax.maps import make_grid
  grid = make_grid(*tip_bounds(shadow, FINGER), VOXEL)
  settings = dict(candidates=CANDIDATES, chunk_size=CANDIDATES, key=jax.random.key(0))
  return shadow, grid, settings


@pytest.fixture(scope="session")
def index_map(problem):
  """The index finger's map of the paper's design on the problem's grid."""
  from ftm_jax.maps import build_map
  hand, grid, s = problem
  return build_map(hand, FINGER, voxel_size=grid.voxel_size, grids={FINGER: grid}, **s)
