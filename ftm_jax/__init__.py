"""ftm_jax: the Fingertip Manipulability assessment of tendon-driven hands, in JAX.

The flat API::

    hand = ftm_jax.load_hand("shadow")                    # or a path to a hand spec (TOML)
    k = ftm_jax.finger_kinematics(hand, "index", q)       # tip, Jacobian, mass matrix (hand frame)
    fi = ftm_jax.force_index(k.jac, C, 0.5, 100.0, D, w)  # eq. 17
    maps = ftm_jax.build_map(hand)                        # every finger's voxelized FtM map
    fig = ftm_jax.view(maps, "maps.html", hand=hand)      # interactive 3D viewer (needs plotly)

Layers, each importing only the ones before it: ``geometry`` (zonotopes) <- ``metrics`` (FI, DMI,
JLI, FtM) <- ``maps`` (with ``hand`` feeding it) <- ``grasp`` / ``design`` <- ``cli``. ``geometry`` and
``metrics`` are pure array math; the names from ``hand``, ``maps``, ``grasp`` and ``design`` (which need
MuJoCo) are imported on first use, so ``import ftm_jax.metrics`` stays light. ``ftm_jax.view``
(:func:`ftm_jax.io.view.view`, the ``view`` extra: plotly) is the notebook entry point of the 3D
viewer: it returns the plotly figure of maps, and writes the offline HTML page given a path.

References:
  Li, Ganguly, Figueredo, Haddadin, "The Fingertip Manipulability Assessment of Tendon-driven
  Multi-fingered Hands", IEEE RA-L 9(3), 2024.
"""

import importlib

from ftm_jax import geometry
from ftm_jax.errors import FtmError
from ftm_jax.metrics import (Assessment, FingerSpec, acceleration_radius, assess, assess_batch,
                             dynamic_manipulability_index, fingertip_manipulability, force_index,
                             hemisphere_directions, joint_limit_index, peak_forces, presets)

__version__ = "0.1.0"

#: name -> module of the names imported on first use.
_LAZY = {
    "Hand": "ftm_jax.hand.model", "Finger": "ftm_jax.hand.model", "load_hand": "ftm_jax.hand.model",
    "FingerKinematics": "ftm_jax.hand.kinematics",
    "finger_kinematics": "ftm_jax.hand.kinematics", "hand_kinematics": "ftm_jax.hand.kinematics",
    "FtmMap": "ftm_jax.maps.ftm_map", "load_map": "ftm_jax.maps.ftm_map",
    "load_maps": "ftm_jax.maps.ftm_map", "save_maps": "ftm_jax.maps.ftm_map",
    "build_map": "ftm_jax.maps.build", "Grid": "ftm_jax.maps.grid",
    "best_pose": "ftm_jax.maps.pose",
    "optimize_grasp": "ftm_jax.grasp", "optimize_design": "ftm_jax.design",
    "sweep_designs": "ftm_jax.design", "stack_designs": "ftm_jax.design",
    "view": "ftm_jax.io.view",
}


def __getattr__(name):
  if name in _LAZY:
    return getattr(importlib.import_module(_LAZY[name]), name)
  raise AttributeError(f"module 'ftm_jax' has no attribute {name!r}")


def __dir__():
  return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "Assessment", "FingerSpec", "FtmError", "acceleration_radius", "assess", "assess_batch",
    "dynamic_manipulability_index", "fingertip_manipulability", "force_index", "geometry",
    "hemisphere_directions", "joint_limit_index", "peak_forces", "presets", *_LAZY,
]
