"""Design studies with FtM: map refinement, and gradients of map scores w.r.t. a finger's design.

* :mod:`ftm_jax.design.refine`: nullspace refinement of a map's per-voxel best configurations
  (:func:`refine_maps`, from :mod:`ftm_jax.maps.refine`; never lowers a voxel's FtM) and map
  comparisons.
* :mod:`ftm_jax.design.objective`: a map's score (mean FtM over the reachable workspace or a task
  region) as a differentiable function of the moment arms, tendon force limits and link lengths,
  through the compiled map program with the candidate set held fixed (:func:`score_program`).
* :mod:`ftm_jax.design.optimize`: projected gradient ascent with optax within bounds and budgets,
  and a rebuild of the map to confirm the gain (:func:`optimize_design`).

References:
  Li et al. 2024, Sec. III-E and Sec. VI (tendon routing optimised with FtM as the guiding metric).
"""

from ftm_jax.design.objective import (Box, Design, Objective, ScoreProgram, apply_design,
                                      box_objective, box_points, design_hand, design_spec,
                                      grid_of, initial_design, link_bodies, points_objective,
                                      resolve_objective, score_map, score_program, sign_pattern,
                                      workspace_objective)
from ftm_jax.design.optimize import (Bounds, DesignResult, capped_simplex, optimize_design, project,
                                     within_bounds)
from ftm_jax.design.refine import (RefineSettings, common_voxel_means, nullspace_basis,
                                   refine_maps, refinement_gain, renormalised_ftm)

__all__ = [
    "Bounds", "Box", "Design", "DesignResult", "Objective", "RefineSettings", "ScoreProgram",
    "apply_design", "box_objective", "box_points", "capped_simplex", "common_voxel_means",
    "design_hand", "design_spec", "grid_of", "initial_design", "link_bodies", "nullspace_basis",
    "optimize_design", "points_objective", "project", "refine_maps", "refinement_gain",
    "renormalised_ftm", "resolve_objective", "score_map", "score_program", "sign_pattern",
    "within_bounds", "workspace_objective",
]
