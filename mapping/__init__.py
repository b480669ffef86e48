"""Object-centric bounded voxel map, depth fusion, frontier, completeness metric.

Pure core: never imports zenoh, pybullet, bridge or sim (open3d only lazily, for PLY export).
"""

from mapping.camera import Camera
from mapping.errors import InvalidInputError, MappingError
from mapping.frame import DepthFrame
from mapping.frontier import FRONTIER_RULES, frontier_mask
from mapping.fusion import backproject, check_intrinsics, depth_to_points
from mapping.io import colors_by_iteration, read_points_ply, write_map_ply, write_points_ply
from mapping.metrics import completeness, voxelize
from mapping.voxel_map import IntegrateStats, Label, MapConfig, VoxelMap

__all__ = [
    "FRONTIER_RULES",
    "Camera",
    "DepthFrame",
    "IntegrateStats",
    "InvalidInputError",
    "Label",
    "MapConfig",
    "MappingError",
    "VoxelMap",
    "backproject",
    "check_intrinsics",
    "colors_by_iteration",
    "completeness",
    "depth_to_points",
    "frontier_mask",
    "read_points_ply",
    "voxelize",
    "write_map_ply",
    "write_points_ply",
]
