"""Polytope geometry: zonotopes, their exact facets, ray shooting and inscribed balls.

Pure array math: no MuJoCo, no files, no plotting.
"""

from ftm_jax.geometry.zonotope import (
    HalfSpaces,
    Ray,
    Zonotope,
    box_zonotope,
    contains_origin,
    facets,
    facets_3d,
    facets_nd,
    inscribed_radius,
    linear_image,
    ray_length,
    ray_lengths,
    shift,
    support,
)

__all__ = [
    "HalfSpaces", "Ray", "Zonotope", "box_zonotope", "contains_origin", "facets", "facets_3d",
    "facets_nd", "inscribed_radius", "linear_image", "ray_length", "ray_lengths", "shift", "support",
]
