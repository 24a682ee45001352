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

from ugp_core.geometry.kdtree import KDTree
from ugp_core.geometry.se3 import apply_transform, make_transform, rotation_from_axis_angle

NORMAL_NEIGHBOURS = 10
MIN_MATCHES = 6  # the 6-dof step needs at least this many point-plane pairs
STEP_TOLERANCE = 1e-4  # rad and m: a smaller step ends the radius
# NearestTargets queries this far beyond ICP's largest radius, so that source points with no
# target nearby need no new query until they have drifted this far (bench pair: ~40 % of the
# source lies outside the overlap).
TRACKING_MARGIN = 0.3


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


@dataclass(frozen=True)
class TargetIndex:
    """What ICP needs of a target cloud, built once: tree (KDTree of its (M, 3) float64 points,
    tree.data) and normals (M, 3) float64 unit surface normals."""

    tree: KDTree
    normals: np.ndarray

    @classmethod
    def build(cls, points: np.ndarray) -> TargetIndex:
        """The index of points (M, 3) (any real dtype)."""
        tree = KDTree(points)
        # A copy: the normals are a view into eigh's (M, 3, 3) eigenvectors, 3x their size.
        return cls(tree, np.ascontiguousarray(surface_normals(tree.data, tree)))


def surface_normals(points: np.ndarray, tree: KDTree) -> np.ndarray:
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


class NearestTargets:
    """Nearest target point of each source point as ICP moves the source, re-queried only where
    the move could have changed it (exact, not an approximation).

    A query keeps each point's two nearest target distances d1 <= d2 within `bound` and its
    position then. A point that has since drifted by less than (d2 - d1) / 2 still has the same
    nearest target (triangle inequality); one with no target within `bound` still has none
    within r while it has drifted by at most bound - r. ICP's steps shrink fast, so after the
    first few only a handful of points are asked again. One instance belongs to one source cloud
    and one target tree."""

    def __init__(self, tree: KDTree, bound: float):
        self.tree, self.bound = tree, float(bound)
        self._anchor: np.ndarray | None = None  # (N, 3) positions at each point's last query
        self._first = np.zeros(0)  # (N,) d1 (inf: no target within bound)
        self._gap = np.zeros(0)  # (N,) d2 - d1 (d2 capped at bound)
        self._nearest = np.zeros(0, np.int64)  # (N,) index of d1's target point

    def _query(self, moved: np.ndarray, which: np.ndarray | slice) -> None:
        distances, nearest = self.tree.query(moved[which], k=2, distance_upper_bound=self.bound)
        second = np.minimum(distances[:, 1], self.bound)
        assert self._anchor is not None
        self._anchor[which] = moved[which]
        self._first[which] = distances[:, 0]
        self._gap[which] = second - distances[:, 0]
        self._nearest[which] = nearest[:, 0]

    def query(self, moved: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """moved (N, 3) float64 (the same source points, moved), radius <= bound ->
        (close (N,) bool: the nearest target is within `radius`, nearest (N,) int64 index of it
        where close)."""
        if radius > self.bound:
            raise ValueError(f"radius {radius} beyond the tracker's bound {self.bound}")
        if self._anchor is None or len(self._anchor) != len(moved):
            count = len(moved)
            self._anchor = np.empty((count, 3))
            self._first, self._gap = np.empty(count), np.empty(count)
            self._nearest = np.empty(count, np.int64)
            self._query(moved, slice(None))
        else:
            drift = np.linalg.norm(moved - self._anchor, axis=1)
            found = np.isfinite(self._first)
            stale = np.where(found, 2.0 * drift >= self._gap, drift > self.bound - radius)
            if stale.any():
                self._query(moved, np.flatnonzero(stale))
        found = np.isfinite(self._first)
        nearest = np.where(found, self._nearest, 0)
        offset = moved - self.tree.data[nearest]
        close = found & (np.einsum("ij,ij->i", offset, offset) < radius * radius)
        return close, nearest


def point_to_plane_icp(
    source: np.ndarray,
    target: np.ndarray,
    initial: np.ndarray,
    radii: tuple[float, ...],
    max_iterations: int,
    target_tree: KDTree | None = None,
    target_normals: np.ndarray | None = None,
    nearest_targets: NearestTargets | None = None,
) -> IcpResult:
    """ICP of source (N, 3) onto target (M, 3) from initial (4, 4), coarse to fine over `radii`
    (m), at most `max_iterations` steps per radius. target_tree / target_normals: reuse them when
    several sources meet one target; nearest_targets: reuse one (of this source and target tree,
    bound >= max(radii)) across several ICP runs of the same source."""
    source = np.asarray(source, np.float64)
    target = np.asarray(target, np.float64)
    if target_tree is None:
        target_tree = KDTree(target)
    tree = target_tree
    normals = surface_normals(target, tree) if target_normals is None else target_normals
    tracker = (
        NearestTargets(tree, max(radii) + TRACKING_MARGIN)
        if nearest_targets is None
        else nearest_targets
    )
    transform = np.asarray(initial, np.float64)
    lost = IcpResult(transform, 0.0, 0.0, 0, 0.0, np.array([1.0, 0.0, 0.0]))
    iterations = 0
    for radius in radii:
        for _ in range(max_iterations):
            moved = apply_transform(source, transform)
            close, nearest = tracker.query(moved, radius)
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
    close, nearest = tracker.query(moved, radii[-1])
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
