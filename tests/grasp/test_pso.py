"""The particle swarm baseline (the paper's method) on the sphere example, on the small maps."""

import jax
import numpy as np

from ftm_jax.grasp import pso_grasp

from grasp_setup import PSO, check_answer


def test_pso_answer_satisfies_eq33(pso, small_maps, sphere):
  check_answer(pso, small_maps, sphere)
  assert pso.method == "pso" and pso.info["swarms"] == 6


def test_gradient_search_reaches_pso_best(grasp, pso):
  """Fixed budgets (the defaults): the gradient search's best is at least the swarm's."""
  assert grasp.objective >= pso.objective, (grasp.objective, pso.objective)


def test_pso_is_deterministic_and_its_record_never_drops(pso, small_maps, sphere):
  """Same key, same swarm: the same answer; the best feasible value seen never decreases, and the
  reported objective is the last of it."""
  again = pso_grasp(small_maps, sphere, key=jax.random.key(0), **PSO)
  assert again.objective == pso.objective and again.assignment == pso.assignment
  np.testing.assert_array_equal(again.params, pso.params)
  assert np.all(np.diff(pso.best_so_far) >= 0)
  # the record is the in-loop value, the objective its re-evaluation (float32, another program)
  np.testing.assert_allclose(pso.best_so_far[-1], pso.objective, rtol=1e-5)
