"""Numpy preprocessing shared by training and the service (one implementation of each step).

Per cloud (N raw points, float32):
    pyramid = build_pyramid(points, PyramidConfig())        # 5 stages, see pyramid.py for shapes
    grid = bev_grid(pyramid.points[0], BEVConfig())          # fixed-resolution square grid
    image = rasterize_bev(pyramid.points[0], grid)           # (512, 512) float32 occupancy
    patches = bev_patch_index(pyramid.points[-1], grid, 3)   # (N_4, 2) int64 superpoint cells
    partition = point_to_node_partition(pyramid.points[1], pyramid.points[-1], K)  # patches
"""

from .bev import BEVConfig, BEVGrid, bev_grid, bev_patch_index, bev_pixel_index, rasterize_bev
from .kdtree import KDTree
from .neighbors import (
    nearest_neighbor,
    nearest_neighbor_in_tree,
    neighbor_counts_in_tree,
    radius_neighbors,
    radius_neighbors_in_tree,
)
from .partition import NodePartition, point_to_node_partition
from .pyramid import (
    DEFAULT_NEIGHBOR_LIMITS,
    Pyramid,
    PyramidConfig,
    build_pyramid,
    calibrate_neighbor_limits,
    pyramid_points,
)
from .se3 import (
    apply_transform,
    inverse_transform,
    is_rotation,
    make_transform,
    random_rotation,
    random_transform,
    rotation_about_z,
    rotation_angle_deg,
    rotation_from_axis_angle,
    transform_from_euler,
)
from .voxel import grid_subsample

__all__ = [
    "DEFAULT_NEIGHBOR_LIMITS",
    "KDTree",
    "BEVConfig",
    "BEVGrid",
    "NodePartition",
    "Pyramid",
    "PyramidConfig",
    "apply_transform",
    "bev_grid",
    "bev_patch_index",
    "bev_pixel_index",
    "build_pyramid",
    "calibrate_neighbor_limits",
    "grid_subsample",
    "inverse_transform",
    "is_rotation",
    "make_transform",
    "nearest_neighbor",
    "nearest_neighbor_in_tree",
    "neighbor_counts_in_tree",
    "point_to_node_partition",
    "pyramid_points",
    "radius_neighbors",
    "radius_neighbors_in_tree",
    "random_rotation",
    "random_transform",
    "rasterize_bev",
    "rotation_about_z",
    "rotation_angle_deg",
    "rotation_from_axis_angle",
    "transform_from_euler",
]
