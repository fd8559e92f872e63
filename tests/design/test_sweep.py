"""Design sweeps (ftm_jax.design.sweep): K designs scored in one compiled call equal the scores of the
K maps rebuilt one by one with ``build_map`` (the same candidates, grid and R_max), which is the
sweep's definition; the designs are batched (vmap) two at a time with K = 3, so one batch is
partial. (Over several devices and processes: tests/test_distributed.py.)"""

import numpy as np
import pytest

from design_setup import FINGER
from ftm_jax.design import objective as O
from ftm_jax.design.sweep import stack_designs, sweep_designs
from ftm_jax.errors import FtmError
from ftm_jax.maps import build_map


def _designs(hand, k, seed=0):
  d0 = O.initial_design(hand, FINGER)
  rng = np.random.default_rng(seed)
  return [d0._replace(moment_arms=d0.moment_arms * rng.uniform(0.7, 1.3, d0.moment_arms.shape),
                      f_max=d0.f_max * rng.uniform(0.7, 1.3, d0.f_max.shape)) for _ in range(k)]


def test_sweep_equals_the_rebuilt_maps(problem, index_map):
  hand, grid, s = problem
  designs = _designs(hand, 3)
  obj = O.workspace_objective(grid)
  res = sweep_designs(hand, FINGER, stack_designs(designs), objective=obj, grid=grid,
                      r_ref=index_map.r_max, batch=2, **s)
  assert res.scores.shape == (3,) and len(np.unique(res.scores)) == 3
  for d, score, reach, r_max in zip(designs, res.scores, res.reachable, res.r_max):
    m = build_map(O.design_hand(hand, FINGER, d), FINGER, voxel_size=grid.voxel_size,
                  grids={FINGER: grid}, r_max={FINGER: index_map.r_max}, **s)
    assert score == pytest.approx(O.score_map(m, obj), rel=1e-5)
    assert reach == m.num_reachable
    assert r_max == pytest.approx(m.metadata["r_max_own"], rel=1e-5)
  assert res.seconds > 0 and res.compile_seconds > 0


def test_bad_sweeps_are_refused(problem):
  hand, grid, s = problem
  a, b = _designs(hand, 2)
  with pytest.raises(FtmError, match="some designs and not in others"):
    stack_designs([a, b._replace(f_max=None)])
  with pytest.raises(FtmError, match="at least one design"):
    stack_designs([])
  with pytest.raises(FtmError, match=">= 1"):
    sweep_designs(hand, FINGER, stack_designs([a, b]), grid=grid, r_ref=1.0, batch=0, **s)
  uneven = stack_designs([a, b])._replace(f_max=np.stack([a.f_max] * 3))
  with pytest.raises(FtmError, match="same leading design axis"):
    sweep_designs(hand, FINGER, uneven, grid=grid, r_ref=1.0, **s)
