"""Map scores, task regions, designed hands and the bounds' projection (NumPy-level; no new compile)."""

import numpy as np
import pytest

from design_setup import FINGER, UNDER_PALM
from ftm_jax.design import objective as O
from ftm_jax.hand.kinematics import compiled_kinematics
from ftm_jax.design import optimize as opt
from ftm_jax.errors import FtmError


def test_scores_of_a_map(problem, index_map):
  grid = index_map.grid
  m = index_map
  assert O.score_map(m, "workspace") == pytest.approx(m.ftm[m.reachable].astype(np.float64).mean(), rel=1e-12)
  box = O.box_objective(grid, *UNDER_PALM)
  inside = box.weights.reshape(m.shape) > 0
  assert O.score_map(m, box) == pytest.approx(m.ftm[inside & m.reachable].sum() / inside.sum())
  pts = O.box_points(m, *UNDER_PALM)
  assert len(pts) == (inside & m.reachable).sum()
  assert O.score_map(m, pts) == pytest.approx(m.ftm[inside & m.reachable].mean())
  assert O.score_map(m, lambda mm: O.Box(*UNDER_PALM)) == O.score_map(m, box)
  with pytest.raises(FtmError):
    O.box_objective(grid, (1.0, 1.0, 1.0), (2.0, 2.0, 2.0))


def test_design_hand(problem):
  hand = problem[0]
  d0 = O.initial_design(hand, FINGER)
  assert d0.lengths == pytest.approx([0.045, 0.025])
  np.testing.assert_array_equal(O.sign_pattern(hand, FINGER) * d0.moment_arms,
                                hand.finger(FINGER).spec.coupling)
  design = d0._replace(moment_arms=d0.moment_arms * 1.1, lengths=d0.lengths * 1.05)
  h2 = O.design_hand(hand, FINGER, design)
  ids = list(O.link_bodies(hand, FINGER))
  np.testing.assert_allclose(np.linalg.norm(h2.mj_model.body_pos[ids], axis=1), design.lengths)
  np.testing.assert_allclose(np.linalg.norm(np.asarray(h2.mjx_model.body_pos)[ids], axis=1),
                             design.lengths, rtol=1e-6)
  assert np.linalg.norm(hand.mj_model.body_pos[ids], axis=1) == pytest.approx(d0.lengths)
  np.testing.assert_allclose(h2.finger(FINGER).spec.coupling,
                             1.1 * hand.finger(FINGER).spec.coupling)
  # the redesigned hand shares the hand's compiled programs (they are keyed by its chains)
  assert compiled_kinematics(h2, (FINGER,)) is compiled_kinematics(hand, (FINGER,))
  assert "redesigned" in h2.spec_text
  same = O.design_hand(hand, FINGER, d0._replace(lengths=None))
  assert same.mjx_model is hand.mjx_model  # lengths unchanged: the model is shared as it is


def test_projection_onto_bounds_and_budgets(problem):
  hand = problem[0]
  d0 = O.initial_design(hand, FINGER)
  bounds = opt.resolve_bounds(hand, FINGER, d0, opt.Bounds(
      moment_arms=(0.005, 0.015), arm_budget="initial", f_max=(20.0, 180.0),
      force_budget="initial"))
  assert bounds["arm_budget"] == pytest.approx(0.2) and bounds["force_budget"] == 800.0
  rng = np.random.default_rng(0)
  wild = d0._replace(moment_arms=d0.moment_arms * rng.uniform(0, 3, d0.moment_arms.shape),
                     f_max=d0.f_max * rng.uniform(0, 3, d0.f_max.shape))
  assert not opt.within_bounds(wild, bounds)
  p = opt.project(wild, bounds)
  assert opt.within_bounds(p, bounds)
  assert p.moment_arms.sum() == pytest.approx(0.2) and p.f_max.sum() == pytest.approx(800.0)
  assert np.all(p.moment_arms[~bounds["mask"]] == 0)
  assert opt.within_bounds(opt.project(p, bounds), bounds)
  np.testing.assert_allclose(opt.project(p, bounds).moment_arms, p.moment_arms, atol=1e-12)
  with pytest.raises(FtmError):
    opt.resolve_bounds(hand, FINGER, d0, opt.Bounds(f_max=(0.1, 100.0)))  # below f_min
