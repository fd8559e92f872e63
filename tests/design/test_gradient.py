"""The design gradient (jax.grad through the compiled map program) against central differences of
rebuilt maps, with the candidate set held fixed.

At the paper's design the score is not differentiable: C4's columns are linearly dependent in
triples (``c1 + c5 = c3 + c7 = -2 c4``), so the torque zonotope has coincident facets whose offsets
move apart at different rates under a perturbation of the moment arms, and one-sided derivatives
differ. The gradient is therefore checked at a generic design nearby (moment arms and force limits
perturbed by up to 20 %), at a step where no voxel's best candidate changes.
"""

import numpy as np
import pytest

from design_setup import FINGER, UNDER_PALM, central_difference_errors
from ftm_jax.design import objective as O
from ftm_jax.maps import build_map

STEPS = (1e-3, 3e-4, 1e-4)  # relative to each parameter's value
RTOL = 1e-3


def _program(problem):
  hand, grid, s = problem
  return O.score_program(hand, FINGER, grid, candidates=s["candidates"],
                         chunk_size=s["chunk_size"], free=("moment_arms", "f_max"))


def _rebuilt(problem, design, r_ref):
  hand, grid, s = problem
  return build_map(O.design_hand(hand, FINGER, design), FINGER, voxel_size=grid.voxel_size,
                   grids={FINGER: grid}, r_max={FINGER: r_ref}, **s)


def test_score_program_equals_rebuilt_map(problem, index_map):
  hand, grid, s = problem
  prog = _program(problem)
  d0 = O.initial_design(hand, FINGER)
  for obj in (O.workspace_objective(grid),
              O.points_objective(grid, O.box_points(index_map, *UNDER_PALM))):
    (score, aux), _ = prog.value_and_grad(d0._replace(lengths=None), s["key"], index_map.r_max,
                                          obj)
    assert float(score) == pytest.approx(O.score_map(index_map, obj), rel=1e-5)
    assert int(aux.reach.sum()) == index_map.num_reachable


def test_gradient_matches_central_differences(problem, index_map):
  hand, grid, s = problem
  rng = np.random.default_rng(0)
  d0 = O.initial_design(hand, FINGER)
  design = d0._replace(moment_arms=d0.moment_arms * rng.uniform(0.8, 1.2, d0.moment_arms.shape),
                       f_max=d0.f_max * rng.uniform(0.8, 1.2, d0.f_max.shape))
  r_ref = index_map.r_max
  obj = O.workspace_objective(grid)
  (score, _), grad = _program(problem).value_and_grad(design._replace(lengths=None), s["key"],
                                                      r_ref, obj)
  base = _rebuilt(problem, design, r_ref)
  assert O.score_map(base, obj) == pytest.approx(float(score), rel=1e-5)
  report = {}
  for field in ("moment_arms", "f_max"):
    x = np.asarray(getattr(design, field))
    e = x * rng.uniform(0.5, 1.5, x.shape) * rng.choice([-1.0, 1.0], x.shape, p=[0.3, 0.7])
    analytic = float(np.sum(np.asarray(getattr(grad, field), np.float64) * e))
    errors = central_difference_errors(lambda d: _rebuilt(problem, d, r_ref),
                                       lambda m: O.score_map(m, obj), design, field, e, analytic,
                                       STEPS, base)
    assert errors, f"{field}: every step switched some voxel's best candidate"
    report[field] = (analytic, errors)
    assert min(errors.values()) < RTOL, f"{field}: gradient vs central differences {errors}"
  print("design gradient vs central differences of rebuilt maps:", report)
