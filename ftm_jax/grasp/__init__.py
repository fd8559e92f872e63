"""Grasp planning on FtM maps: the paper's Sec. V (eqs. 32-33), by gradients and by particle swarm.

* :mod:`ftm_jax.grasp.objects`: sphere, box, cylinder (signed distance, surface normals, mass);
* :mod:`ftm_jax.grasp.problem`: :class:`GraspProblem`, :func:`sphere_problem` (the paper's example),
  :func:`box_problem`, :func:`cylinder_problem`;
* :mod:`ftm_jax.grasp.rotations`: :class:`ObjectPose` and the search vector;
* :mod:`ftm_jax.grasp.wrench`: the grasp wrench quality with friction pyramids and the fingers'
  force polytopes (LPs);
* :mod:`ftm_jax.grasp.support`: its closed-form support functions, what the searches climb;
* :mod:`ftm_jax.grasp.hold`: wrench quality and weight resistance of a grasp at finger poses;
* :mod:`ftm_jax.grasp.collision`: the collision penalties (capsules, signed distance);
* :mod:`ftm_jax.grasp.fields`: what the objective reads of the maps (and per voxel of the hand);
* :mod:`ftm_jax.grasp.score`: eq. 32 or the wrench quality, eq. 33, penalties (:func:`evaluate`);
* :mod:`ftm_jax.grasp.starts`: start poses and the search box;
* :mod:`ftm_jax.grasp.result`: :class:`GraspResult`;
* :mod:`ftm_jax.grasp.search`: :func:`optimize_grasp`, multi-start Adam over the object pose and the
  finger-to-contact assignment, answers verified;
* :mod:`ftm_jax.grasp.pso`: :func:`pso_grasp`, the paper's particle swarm on the same footing, and
  :func:`standard_swarm`;
* :mod:`ftm_jax.grasp.scene`: the hand and the object in MuJoCo, its collision detection;
* :mod:`ftm_jax.grasp.verify`: :func:`verify_grasp`, IK to the exact contacts, the checks and a
  status;
* :mod:`ftm_jax.grasp.simulate`: :func:`simulate_grasp`, the grasp held in MuJoCo.

The picture of an answer is :func:`ftm_jax.io.grasp_figure.grasp_figure` (matplotlib), the command
line ``ftm-jax grasp`` is :mod:`ftm_jax.cli.grasp`.

References:
  Li et al. 2024, Sec. V, Fig. 7.
"""

from ftm_jax.grasp.hold import Hold, assess_hold
from ftm_jax.grasp.objects import Shape, make_shape
from ftm_jax.grasp.problem import (GraspProblem, box_problem, cylinder_problem, make_problem,
                                   sphere_problem)
from ftm_jax.grasp.pso import pso_grasp, standard_swarm
from ftm_jax.grasp.result import GraspResult
from ftm_jax.grasp.rotations import ObjectPose
from ftm_jax.grasp.score import Objective, Weights, evaluate
from ftm_jax.grasp.search import optimize_grasp
from ftm_jax.grasp.simulate import Simulation, simulate_grasp
from ftm_jax.grasp.verify import FingerCheck, Verification, interpolation_bound, verify_grasp

__all__ = ["FingerCheck", "GraspProblem", "GraspResult", "Hold", "ObjectPose", "Objective", "Shape",
           "Simulation", "Verification", "Weights", "box_problem", "cylinder_problem", "evaluate",
           "assess_hold", "interpolation_bound", "make_problem", "make_shape", "optimize_grasp",
           "pso_grasp", "simulate_grasp", "sphere_problem", "standard_swarm", "verify_grasp"]
