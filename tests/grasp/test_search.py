"""The gradient search (and the PSO baseline) on the paper's sphere example, on the small maps."""

import jax
import numpy as np

from ftm_jax.grasp import optimize_grasp, sphere_problem
from ftm_jax.grasp import problem as gp
from ftm_jax.grasp.search import assignment_batch

from grasp_setup import SEARCH, check_answer


def test_gradient_answer_satisfies_eq33_and_is_consistent(grasp, small_maps, sphere):
  check_answer(grasp, small_maps, sphere)
  assert grasp.method == "adam" and grasp.info["num_assignments"] == 6
  assert len(grasp.trace) == len(grasp.best_so_far) == grasp.info["total_steps"] + 1
  assert np.all(np.diff(grasp.best_so_far) >= 0)
  assert grasp.best_so_far[-1] >= grasp.objective * (1 - 1e-5)
  assert np.max(grasp.trace) <= grasp.best_so_far[-1] * (1 + 1e-6)


def test_deterministic_for_a_key(small_maps, sphere, grasp):
  again = optimize_grasp(small_maps, sphere, key=jax.random.key(0), **SEARCH)
  assert again.objective == grasp.objective and again.assignment == grasp.assignment
  np.testing.assert_array_equal(again.params, grasp.params)
  np.testing.assert_array_equal(again.trace, grasp.trace)


def test_stopped_run_is_the_beginning_of_the_full_run(small_maps, sphere, grasp):
  k = 40
  short = optimize_grasp(small_maps, sphere, key=jax.random.key(0), stop_after=k, **SEARCH)
  np.testing.assert_allclose(short.best_so_far[:k], grasp.best_so_far[:k], rtol=1e-5)
  assert short.info["stopped_after"] == k


def test_unsatisfiable_problem_returns_no_pose(small_maps):
  """A sphere of 0.5 m: no two fingertips reach contacts that far apart."""
  big = sphere_problem(0.5)
  res = optimize_grasp(small_maps, big, key=jax.random.key(0), **SEARCH)
  assert res.feasible is False and res.pose is None and res.assignment is None
  assert res.objective == 0.0 and res.params is None and res.contacts is None
  assert "no start reached a feasible pose" in res.info["message"]
  assert np.all(res.best_so_far == 0)


def test_many_contacts_use_random_assignments():
  p = gp.make_problem(np.eye(3).tolist() + [[0, 0, -1.0], [-1.0, 0, 0]],
                      ["thumb", "index", "middle"])
  table, enumerated = assignment_batch(jax.random.key(0), p, 16, max_assignments=10)
  assert not enumerated and table.shape == (16, 3)
  assert all(len(set(r)) == 3 for r in table) and table.max() < 5
  table, enumerated = assignment_batch(jax.random.key(0), p, 64, max_assignments=120)
  assert enumerated and table.shape == (60, 3)
