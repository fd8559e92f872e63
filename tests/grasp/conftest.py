"""Fixtures for the grasp tests: one gradient search, one particle swarm and one verification of
the paper's sphere example on the shared small maps (``small_maps``: 4 mm voxels, 2^15 candidates).

Each distinct search configuration compiles its own program (10-25 s on a 2-core CPU), so every test
reuses these (the unsatisfiable problem has the same shapes, so it reuses the compiled search too).
"""

import jax
import pytest
from grasp_setup import PSO, SEARCH, SMALL


@pytest.fixture(scope="session")
def sphere():
  from ftm_jax.grasp import sphere_problem
  return sphere_problem()


@pytest.fixture(scope="session")
def grasp(small_maps, sphere):
  from ftm_jax.grasp import optimize_grasp
  return optimize_grasp(small_maps, sphere, key=jax.random.key(0), **SEARCH)


@pytest.fixture(scope="session")
def pso(small_maps, sphere):
  from ftm_jax.grasp import pso_grasp
  return pso_grasp(small_maps, sphere, key=jax.random.key(0), **PSO)


@pytest.fixture(scope="session")
def verification(shadow, small_maps, sphere, grasp):
  from ftm_jax.grasp import verify_grasp
  return verify_grasp(shadow, small_maps, sphere, grasp)


@pytest.fixture(scope="session")
def verified(shadow, small_maps, sphere):
  """The verified search (with the hand: collision penalties, answers verified) on the sphere."""
  from ftm_jax.grasp import optimize_grasp
  return optimize_grasp(small_maps, sphere, key=jax.random.key(0), hand=shadow, **SMALL)
