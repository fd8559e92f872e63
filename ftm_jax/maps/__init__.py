"""Workspace maps: voxelized FtM assessment per finger (paper Sec. III-E, IV)."""

from ftm_jax.maps.build import build_map, workspace_bounds
from ftm_jax.maps.compare import common_voxel_means, refinement_gain, renormalised_ftm
from ftm_jax.maps.ftm_map import FtmMap, load_map, load_maps, save_maps
from ftm_jax.maps.grid import Grid, make_grid, trilinear
from ftm_jax.maps.pose import PoseResult, PoseTable, best_pose, pose_table
from ftm_jax.maps.refine import RefineSettings, refine_maps

__all__ = ["FtmMap", "Grid", "PoseResult", "PoseTable", "RefineSettings", "best_pose", "build_map",
           "common_voxel_means", "load_map", "load_maps", "make_grid", "pose_table",
           "refine_maps", "refinement_gain", "renormalised_ftm", "save_maps", "trilinear",
           "workspace_bounds"]
