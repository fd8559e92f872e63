"""Per-configuration metrics of the paper: FI (eq. 17), DMI (eq. 20), JLI (eq. 23), FtM (eq. 24).

Pure array math on top of :mod:`ftm_jax.geometry`: no MuJoCo, no files, no plotting.
"""

from ftm_jax.metrics import presets
from ftm_jax.metrics.composite import Assessment, assess, assess_batch, fingertip_manipulability
from ftm_jax.metrics.directions import (PAPER_DIRECTIONS, PAPER_WEIGHTS, hemisphere_directions,
                                        rotate_directions, rotation_between)
from ftm_jax.metrics.dynamic import acceleration_map, dynamic_manipulability_index
from ftm_jax.metrics.force import pinv_transpose, torque_facets
from ftm_jax.metrics.front import acceleration_radius, force_index, peak_forces
from ftm_jax.metrics.joint_limits import joint_limit_index, joint_penalty
from ftm_jax.metrics.spec import FingerSpec
from ftm_jax.metrics.surface import mean_peak_force_surface, surface_integrals

__all__ = [
    "Assessment", "FingerSpec", "PAPER_DIRECTIONS", "PAPER_WEIGHTS", "acceleration_map",
    "acceleration_radius", "assess", "assess_batch", "dynamic_manipulability_index", "fingertip_manipulability",
    "force_index", "hemisphere_directions", "joint_limit_index", "joint_penalty",
    "mean_peak_force_surface", "peak_forces",
    "pinv_transpose", "presets", "rotate_directions", "rotation_between", "surface_integrals",
    "torque_facets",
]
