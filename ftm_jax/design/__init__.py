"""Design studies with FtM: gradients of map scores w.r.t. a finger's design, and their optimisation.

* :mod:`ftm_jax.design.objective`: a map's score (mean FtM over the reachable workspace or a task
  region) as a differentiable function of the moment arms, tendon force limits and link lengths,
  through the map builder's candidate loop with the candidate set held fixed (:func:`score_program`).
* :mod:`ftm_jax.design.optimize`: projected gradient ascent with optax within bounds and budgets,
  and a rebuild of the map to confirm the gain (:func:`optimize_design`).
* :mod:`ftm_jax.design.sweep`: K designs scored in one compiled call, over one device or every
  device of every process (:func:`sweep_designs`).

Nullspace refinement of a map's poses is :func:`ftm_jax.maps.refine_maps`; maps compared on one DMI
scale are in :mod:`ftm_jax.maps.compare`.

References:
  Li et al. 2024, Sec. III-E and Sec. VI (tendon routing optimised with FtM as the guiding metric).
"""

from ftm_jax.design.objective import (Box, Design, Objective, ScoreProgram, apply_design,
                                      box_objective, box_points, design_hand, design_spec,
                                      initial_design, link_bodies, points_objective,
                                      resolve_objective, score_map, score_program, sign_pattern,
                                      workspace_objective)
from ftm_jax.design.optimize import (Bounds, DesignResult, capped_simplex, optimize_design, project,
                                     within_bounds)
from ftm_jax.design.sweep import SweepResult, stack_designs, sweep_designs

__all__ = [
    "Bounds", "Box", "Design", "DesignResult", "Objective", "ScoreProgram", "apply_design",
    "box_objective", "box_points", "capped_simplex", "design_hand", "design_spec",
    "initial_design", "link_bodies", "optimize_design", "points_objective", "project",
    "resolve_objective", "score_map", "score_program", "sign_pattern", "stack_designs",
    "SweepResult", "sweep_designs", "within_bounds", "workspace_objective",
]
