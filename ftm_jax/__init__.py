"""ftm_jax: the Fingertip Manipulability assessment of tendon-driven hands, in JAX.

References:
  Li, Ganguly, Figueredo, Haddadin, "The Fingertip Manipulability Assessment of Tendon-driven
  Multi-fingered Hands", IEEE RA-L 9(3), 2024.
"""

from ftm_jax import geometry
from ftm_jax.errors import FtmError
from ftm_jax.metrics import (Assessment, FingerSpec, acceleration_radius, assess,
                             dynamic_manipulability_index, fingertip_manipulability, force_index,
                             hemisphere_directions, joint_limit_index, peak_forces, presets)

__version__ = "0.1.0"

__all__ = [
    "Assessment", "FingerSpec", "FtmError", "acceleration_radius", "assess",
    "dynamic_manipulability_index", "fingertip_manipulability", "force_index", "geometry",
    "hemisphere_directions", "joint_limit_index", "peak_forces", "presets",
]
