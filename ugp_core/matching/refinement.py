"""Point-to-plane ICP: the last stage after a global estimate, and the ground-truth check's tool.

From a transform that is right to within about a voxel and a degree or two, ICP on the voxelised
clouds settles on the nearby consistent alignment; correspondence radii shrink coarse to fine and
each radius stops early once a step moves the source by less than STEP_TOLERANCE. Point-to-plane,
not point-to-point: point-to-point slides along the scan rings, whose yaw it barely constrains.

The normal equations' Hessian at the end also says how well each direction is constrained: on a
straight road (a corridor) the translation along the road rests on a few poles and facades, and
the smallest translational eigenvalue per point is a small fraction of the largest
(`translation_conditioning`). Callers use it to doubt such answers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ugp_core.geometry.se3 import apply_transform, make_transform, rotation_from_axis_angle

NORMAL_NEIGHBOURS = 10
MIN_MATCHES = 6  # the 6-dof step needs at least this many point-plane pairs
STEP_TOLERANCE = 1e-4  # rad and m: a smaller step ends the radius


@dataclass(frozen=True)
class IcpResult:
    """transform: (4, 4) float64; fitness: share of source points within the last radius of the
    target (0 when ICP lost the clouds); rmse: of those point-plane residuals (m); iterations:
    steps taken over all radii; translation_conditioning: smallest / largest eigenvalue of the
    translation block of the final Hessian, in [0, 1] (0 when undetermined); weakest_direction:
    (3,) unit eigenvector of that smallest eigenvalue, in the target frame (x when undetermined)."""

    transform: np.ndarray
    fitness: float
    rmse: float
    iterations: int
    translation_conditioning: float
    weakest_direction: np.ndarray


def surface_normals(points: np.ndarray, tree: cKDTree) -> np.ndarray:
    """(M, 3) unit normals of points (M, 3): the least-variance axis of each NORMAL_NEIGHBOURS."""
    _, neighbours = tree.query(points, k=min(NORMAL_NEIGHBOURS, len(points)))
    local = points[neighbours] - points[neighbours].mean(axis=1, keepdims=True)
    _, vectors = np.linalg.eigh(np.einsum("mki,mkj->mij", local, local))
    return vectors[:, :, 0]


def _plane_system(
    moved: np.ndarray, target: np.ndarray, normals: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Jacobian (K, 6) [rotation, translation], residuals (K,) and Hessian (6, 6) of
    sum ((R p + t - q) . n)^2 linearised at the identity, for K point-plane pairs."""
    residual = np.einsum("ij,ij->i", moved - target, normals)
    jacobian = np.concatenate([np.cross(moved, normals), normals], axis=1)
    return jacobian, residual, jacobian.T @ jacobian


def _step(jacobian: np.ndarray, residual: np.ndarray, hessian: np.ndarray) -> np.ndarray:
    """(6,) Gauss-Newton update [rotation vector, translation]."""
    return np.linalg.solve(hessian + 1e-9 * np.eye(6), -jacobian.T @ residual)


def _as_transform(update: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(update[:3]))
    rotation = np.eye(3) if angle < 1e-12 else rotation_from_axis_angle(update[:3] / angle, angle)
    return make_transform(rotation, update[3:])


def _conditioning(hessian: np.ndarray) -> tuple[float, np.ndarray]:
    """(smallest / largest translational eigenvalue, (3,) unit eigenvector of the smallest)."""
    eigenvalues, eigenvectors = np.linalg.eigh(hessian[3:, 3:])
    if eigenvalues[-1] <= 0:
        return 0.0, np.array([1.0, 0.0, 0.0])
    return float(max(eigenvalues[0], 0.0) / eigenvalues[-1]), eigenvectors[:, 0]


def point_to_plane_icp(
    source: np.ndarray,
    target: np.ndarray,
    initial: np.ndarray,
    radii: tuple[float, ...],
    max_iterations: int,
    target_tree: cKDTree | None = None,
    target_normals: np.ndarray | None = None,
) -> IcpResult:
    """ICP of source (N, 3) onto target (M, 3) from initial (4, 4), coarse to fine over `radii`
    (m), at most `max_iterations` steps per radius. target_tree / target_normals: reuse them when
    several sources meet one target."""
    source = np.asarray(source, np.float64)
    target = np.asarray(target, np.float64)
    tree = cKDTree(target) if target_tree is None else target_tree
    normals = surface_normals(target, tree) if target_normals is None else target_normals
    transform = np.asarray(initial, np.float64)
    lost = IcpResult(transform, 0.0, 0.0, 0, 0.0, np.array([1.0, 0.0, 0.0]))
    iterations = 0
    for radius in radii:
        for _ in range(max_iterations):
            moved = apply_transform(source, transform)
            distances, nearest = tree.query(moved, distance_upper_bound=radius)
            close = np.isfinite(distances)
            if close.sum() < MIN_MATCHES:
                return lost
            jacobian, residual, hessian = _plane_system(
                moved[close], target[nearest[close]], normals[nearest[close]]
            )
            update = _step(jacobian, residual, hessian)
            transform = _as_transform(update) @ transform
            iterations += 1
            if np.abs(update).max() < STEP_TOLERANCE:
                break
    moved = apply_transform(source, transform)
    distances, nearest = tree.query(moved, distance_upper_bound=radii[-1])
    close = np.isfinite(distances)
    if close.sum() < MIN_MATCHES:
        return lost
    _, residual, hessian = _plane_system(
        moved[close], target[nearest[close]], normals[nearest[close]]
    )
    conditioning, weakest = _conditioning(hessian)
    return IcpResult(
        transform=transform,
        fitness=float(close.mean()),
        rmse=float(np.sqrt(np.mean(residual**2))),
        iterations=iterations,
        translation_conditioning=conditioning,
        weakest_direction=weakest,
    )
