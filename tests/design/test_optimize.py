"""Optimising the index finger's moment arms (C4's sign pattern, initial 10 mm) for the whole
workspace and for a task region under the palm: the rebuilt maps score higher, within the bounds."""

import numpy as np
import pytest

from design_setup import FINGER, UNDER_PALM
from ftm_jax.design import objective as O
from ftm_jax.design import optimize as opt

#: Moment arms between 5 and 15 mm, their sum fixed at the paper's (20 entries x 10 mm): the optimiser
#: may only redistribute moment arm between tendons and joints, not scale the finger up.
BOUNDS = opt.Bounds(moment_arms=(0.005, 0.015), arm_budget="initial")
#: Least relative gain of the rebuilt map's score over the paper's design (measured with these
#: settings, 12 steps: +59.9 % and +43.6 %).
MIN_GAIN = {"workspace": 0.3, "under_palm": 0.3}
OBJECTIVES = {"workspace": "workspace",
              "under_palm": lambda m: O.box_points(m, *UNDER_PALM)}


def test_capped_simplex_projection():
  rng = np.random.default_rng(0)
  y = rng.uniform(-1, 3, 20)
  x = opt.capped_simplex(y, np.zeros(20), np.ones(20), 7.0)
  assert x.min() >= 0 and x.max() <= 1 and x.sum() == pytest.approx(7.0, rel=1e-9)
  # optimality: moving mass between two free coordinates does not get closer to y
  free = (x > 1e-9) & (x < 1 - 1e-9)
  assert np.ptp((y - x)[free]) < 1e-9


@pytest.mark.parametrize("name", list(OBJECTIVES))
def test_optimised_moment_arms_beat_the_paper(problem, index_map, name):
  hand, grid, s = problem
  res = opt.optimize_design(hand, FINGER, objective=OBJECTIVES[name], params=("moment_arms",),
                            bounds=BOUNDS, steps=12, learning_rate=0.05, grid=grid,
                            voxel_size=grid.voxel_size, **s)
  assert res.r_ref == index_map.r_max  # the paper's design's R_max is the fixed DMI reference
  assert res.rebuilt_initial == pytest.approx(res.score_initial, rel=1e-5)
  assert res.rebuilt_final == pytest.approx(res.score_best, rel=1e-5)
  assert opt.within_bounds(res.design, res.bounds)
  assert np.all(np.sign(res.design.moment_arms) == np.abs(O.sign_pattern(hand, FINGER)))
  np.testing.assert_array_equal(res.map_final.reachable, index_map.reachable)
  print(f"{name}: paper {res.rebuilt_initial:.4g} N -> optimised {res.rebuilt_final:.4g} N "
        f"({100 * res.gain:+.1f} %), moment arms (mm):\n{np.round(1000 * res.design.moment_arms, 2)}")
  assert res.gain > MIN_GAIN[name]
