"""Workspace maps: voxelized FtM assessment per finger (paper Sec. III-E, IV)."""

from ftm_jax.maps.build import Grid, build_map, dls_step, make_grid, workspace_bounds
from ftm_jax.maps.ftm_map import FtmMap, load_map, load_maps, save_maps, trilinear
from ftm_jax.maps.pose import PoseResult, best_pose
from ftm_jax.maps.refine import RefineSettings, refine_maps

__all__ = ["FtmMap", "Grid", "PoseResult", "RefineSettings", "best_pose", "build_map", "dls_step",
           "load_map", "load_maps", "make_grid", "refine_maps", "save_maps", "trilinear",
           "workspace_bounds"]
