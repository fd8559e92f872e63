"""Grasp planning on FtM maps: the paper's Sec. V (eqs. 32-33), by gradients and by particle swarm.

* :mod:`ftm_jax.grasp.problem`: :class:`GraspProblem`, :func:`sphere_problem` (the paper's example);
* :mod:`ftm_jax.grasp.rotations`: :class:`ObjectPose` and the search vector;
* :mod:`ftm_jax.grasp.fields`: what the objective reads of the maps;
* :mod:`ftm_jax.grasp.score`: the eq. 32 objective and eq. 33 constraint (:func:`evaluate`);
* :mod:`ftm_jax.grasp.starts`: start poses and the search box;
* :mod:`ftm_jax.grasp.search`: :func:`optimize_grasp`, multi-start Adam over the object pose and the
  finger-to-contact assignment;
* :mod:`ftm_jax.grasp.pso`: :func:`pso_grasp`, the paper's particle swarm on the same footing;
* :mod:`ftm_jax.grasp.verify`: :func:`verify_grasp`, IK to the exact contacts and the metrics
  computed directly, beside the map's interpolated values.

The picture of an answer is :func:`ftm_jax.io.grasp_figure.grasp_figure` (matplotlib), the command
line ``ftm-jax grasp`` is :mod:`ftm_jax.cli.grasp`.

References:
  Li et al. 2024, Sec. V, Fig. 7.
"""

from ftm_jax.grasp.problem import GraspProblem, make_problem, sphere_problem
from ftm_jax.grasp.pso import pso_grasp
from ftm_jax.grasp.rotations import ObjectPose
from ftm_jax.grasp.score import Weights, evaluate
from ftm_jax.grasp.search import GraspResult, optimize_grasp
from ftm_jax.grasp.verify import FingerCheck, Verification, interpolation_bound, verify_grasp

__all__ = ["FingerCheck", "GraspProblem", "GraspResult", "ObjectPose", "Verification", "Weights",
           "evaluate", "interpolation_bound", "make_problem", "optimize_grasp", "pso_grasp",
           "sphere_problem", "verify_grasp"]
