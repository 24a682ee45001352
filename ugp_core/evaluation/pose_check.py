"""Is a pair's ground truth right? ICP from the given transform, and how far it moves.

Poses from SLAM or GNSS/INS are estimates: a loop-closure jump or a drifting segment gives a
"ground truth" that a correct registration would be scored against wrongly. Point-to-plane ICP on
0.3 m voxel means, started at the ground truth, settles on the nearby consistent alignment (point
to point would slide along the scan rings, whose yaw it barely constrains); a pair whose ICP
correction exceeds a bound (or that ICP cannot align at all) is dropped: its ground truth is
either wrong or cannot be confirmed, and neither can score a registration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ugp_core.data.registration_pair import RegistrationPair
from ugp_core.geometry import grid_subsample
from ugp_core.geometry.se3 import apply_transform, make_transform, rotation_from_axis_angle
from ugp_core.metrics import registration_errors

ICP_VOXEL = 0.3  # m
ICP_RADII = (1.0, 0.5, 0.3)  # m: correspondence distance, coarse to fine, ICP_ITERATIONS each
ICP_ITERATIONS = 15
# Share of source voxels within the last radius of a target voxel below which ICP found nothing
# to align. Measured on MulRan OS1-64 keyframes (0.3 m voxels): pairs whose poses ICP confirms
# (corrections <= 0.4 deg / 0.1 m) reach 0.27-0.52 at 10-13 m and 0.15-0.29 at 20-26 m; where
# ICP cannot confirm them the landscape is flat and it wanders by degrees and metres at 0.02-0.1.
MIN_FITNESS = 0.05
NORMAL_NEIGHBOURS = 10


@dataclass(frozen=True)
class PoseCheck:
    rotation_deg: float  # ICP correction of the ground truth
    translation_m: float
    fitness: float  # share of source voxels within the finest radius after ICP

    def consistent(self, max_rotation_deg: float = 1.0, max_translation_m: float = 0.3) -> bool:
        return (
            self.fitness >= MIN_FITNESS
            and self.rotation_deg <= max_rotation_deg
            and self.translation_m <= max_translation_m
        )


def surface_normals(points: np.ndarray, tree: cKDTree) -> np.ndarray:
    """(M, 3) unit normals of points (M, 3): the least-variance axis of each NORMAL_NEIGHBOURS."""
    _, neighbours = tree.query(points, k=min(NORMAL_NEIGHBOURS, len(points)))
    local = points[neighbours] - points[neighbours].mean(axis=1, keepdims=True)
    _, vectors = np.linalg.eigh(np.einsum("mki,mkj->mij", local, local))
    return vectors[:, :, 0]


def _plane_step(moved: np.ndarray, target: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(4, 4) small motion minimising sum ((R p + t - q) . n)^2, linearised in the rotation."""
    residual = np.einsum("ij,ij->i", moved - target, normals)
    jacobian = np.concatenate([np.cross(moved, normals), normals], axis=1)
    hessian = jacobian.T @ jacobian + 1e-9 * np.eye(6)
    update = np.linalg.solve(hessian, -jacobian.T @ residual)
    angle = float(np.linalg.norm(update[:3]))
    rotation = np.eye(3) if angle < 1e-12 else rotation_from_axis_angle(update[:3] / angle, angle)
    return make_transform(rotation, update[3:])


def icp(source: np.ndarray, target: np.ndarray, initial: np.ndarray) -> tuple[np.ndarray, float]:
    """Point-to-plane ICP of source (N, 3) onto target (M, 3) float64 from initial (4, 4);
    returns the (4, 4) float64 transform and the final fitness."""
    tree = cKDTree(target)
    normals = surface_normals(target, tree)
    transform = np.asarray(initial, np.float64)
    fitness = 0.0
    for radius in ICP_RADII:
        for _ in range(ICP_ITERATIONS):
            moved = apply_transform(source, transform)
            distances, nearest = tree.query(moved, distance_upper_bound=radius)
            close = np.isfinite(distances)
            fitness = float(close.mean())
            if close.sum() < 6:
                return transform, 0.0
            transform = (
                _plane_step(moved[close], target[nearest[close]], normals[nearest[close]])
                @ transform
            )
    return transform, fitness


def check_ground_truth(pair: RegistrationPair) -> PoseCheck:
    """ICP correction of pair.transform (see module docstring)."""
    source = grid_subsample(pair.source, ICP_VOXEL).astype(np.float64)
    target = grid_subsample(pair.target, ICP_VOXEL).astype(np.float64)
    refined, fitness = icp(source, target, pair.transform)
    rotation, translation = registration_errors(refined, pair.transform)
    return PoseCheck(float(rotation), float(translation), fitness)
