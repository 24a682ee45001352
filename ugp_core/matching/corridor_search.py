"""Corridor search: re-locate an alignment along the one direction the scene leaves unconstrained.

On a straight road the network's matches can hold the scans in place: real OS1-64 keyframes
(MulRan Riverside02, the validation drive), 10-25 m apart, came back with 0.1-2 m of translation
in 13 of 16 wrong answers, the rotation right. Near the sensor, where both scans are dense, the
ground rings and the road edges coincide at that zero shift, so the overlap fitness of all points
prefers it to the true one (0.37-0.53 against 0.06-0.34 at the ground truth, 20 m apart).

Upright structure does not: trunks, poles, walls and hedge faces (surface normals within
UPRIGHT_MAX_NZ of horizontal) sit where they are in the world. The score of an alignment is the
intersection over union of the voxels those points occupy in the two clouds, inside the region
both sensors saw (within COMMON_RADIUS of both origins, horizontally), so that neither the dense
near field nor the part one scan never saw weighs in. On the same 24 MulRan pairs it was higher
at the ground truth than at 15 of the 16 wrong answers, and within 0.01 of it at the 8 right ones.

The search slides the aligned source along the weakest translational direction of ICP (the road)
over +-SEARCH_RANGE, scores each shift on PROFILE_VOXEL voxels (coarse enough to forgive a degree
of yaw at 30 m) at the best of a few lateral offsets (+-LATERAL_RANGE, horizontally across that
direction: at a held alignment the direction ICP reports is off the road's by a few degrees, and
on MulRan 20 m apart the truth lay 1-3 m beside the line it spans; searched along the line only,
the truth ranked 4th-23rd among the profile's peaks in 6 of 7 failures, with the offsets 1st in 5
and 2nd in 1), runs ICP from the PEAKS best local maxima and keeps the candidate with the best
score on SCORE_VOXEL voxels, if it beats the start's by MIN_GAIN. Its cost is bounded: a fixed
number of shifts, at most PEAKS ICP runs on a quarter of the points and one on all of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ugp_core.geometry.kdtree import KDTree
from ugp_core.geometry.se3 import apply_transform
from ugp_core.matching.refinement import point_to_plane_icp

UPRIGHT_MAX_NZ = 0.8  # |normal z| below this: a vertical-ish surface, not ground or a roof
COMMON_RADIUS = 30.0  # m, horizontal, from both sensor origins
SEARCH_RANGE = 45.0  # m either way: beyond the 40 m between scans that the product takes
SEARCH_STEP = 0.5  # m
LATERAL_RANGE = 3.0  # m either side, horizontally across the search direction
LATERAL_STEP = 1.0  # m
PROFILE_VOXEL = 1.0  # m
SCORE_VOXEL = 0.5  # m
PEAKS = 3
MIN_SHIFT = 2.0  # m: peaks closer to the start are the start's own
MIN_GAIN = 1.15  # a re-located alignment must score this much higher than the start
CANDIDATE_STRIDE = 4
_KEY_OFFSET = 1 << 20  # voxel indices +-2^20 fit 21 bits each of an int64 key


@dataclass(frozen=True)
class CorridorSearch:
    """transform: (4, 4) float64, the re-located alignment when `moved`, else the start;
    shift: m along the direction from the start to the chosen peak (0 when not moved);
    overlap_before / overlap: structure overlap (SCORE_VOXEL IoU) of the start / of `transform`."""

    transform: np.ndarray
    moved: bool
    shift: float
    overlap_before: float
    overlap: float


def upright_points(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(K, 3) float64 points of points (N, 3) whose unit normals (N, 3) are near horizontal."""
    return np.asarray(points, np.float64)[np.abs(normals[:, 2]) < UPRIGHT_MAX_NZ]


def _voxel_keys(points: np.ndarray, voxel: float) -> np.ndarray:
    cells = np.floor(points / voxel).astype(np.int64) + _KEY_OFFSET
    return (cells[:, 0] << 42) | (cells[:, 1] << 21) | cells[:, 2]


def _in_common_region(xy: np.ndarray, source_origin: np.ndarray) -> np.ndarray:
    """(K,) bool: xy (K, 2) within COMMON_RADIUS of the target's origin and of source_origin."""
    limit = COMMON_RADIUS * COMMON_RADIUS
    offset = xy - source_origin[:2]
    return (np.einsum("ij,ij->i", xy, xy) < limit) & (np.einsum("ij,ij->i", offset, offset) < limit)


class _TargetVoxels:
    """The voxels occupied by upright target points (M, 3) at one size: sorted unique keys (V,)
    and their centres' xy (V, 2), so that each score only selects the common region."""

    def __init__(self, points: np.ndarray, voxel: float):
        self.voxel = voxel
        self.keys, first = np.unique(_voxel_keys(points, voxel), return_index=True)
        self.xy = (np.floor(points[first, :2] / voxel) + 0.5) * voxel

    def score(self, source: np.ndarray, transform: np.ndarray) -> float:
        """overlap of source (K, 3) under transform (4, 4), its sensor at transform's origin."""
        return self.overlap(apply_transform(source, transform), transform[:3, 3])

    def overlap(self, moved_source: np.ndarray, source_origin: np.ndarray) -> float:
        """IoU of the voxels of moved_source (K, 3) with the target's, in the common region."""
        source_keys, first = np.unique(_voxel_keys(moved_source, self.voxel), return_index=True)
        source_xy = (np.floor(moved_source[first, :2] / self.voxel) + 0.5) * self.voxel
        source_keys = source_keys[_in_common_region(source_xy, source_origin)]
        target_keys = self.keys[_in_common_region(self.xy, source_origin)]
        if source_keys.size == 0 or target_keys.size == 0:
            return 0.0
        position = np.minimum(np.searchsorted(target_keys, source_keys), target_keys.size - 1)
        shared = int(np.count_nonzero(target_keys[position] == source_keys))
        return shared / (source_keys.size + target_keys.size - shared)


def structure_overlap(
    source_upright: np.ndarray, target_upright: np.ndarray, transform: np.ndarray, voxel: float
) -> float:
    """IoU of the voxels occupied by source_upright (K, 3) under transform (4, 4) and by
    target_upright (L, 3), both within COMMON_RADIUS of both sensor origins (voxel centres,
    horizontally); 0.0 when either is empty there."""
    transform = np.asarray(transform, np.float64)
    if len(source_upright) == 0 or len(target_upright) == 0:
        return 0.0
    return _TargetVoxels(np.asarray(target_upright, np.float64), voxel).score(
        source_upright, transform
    )


def _across(direction: np.ndarray) -> np.ndarray:
    """(3,) unit horizontal direction perpendicular to direction (3,) (x when it is vertical)."""
    horizontal = np.array([-direction[1], direction[0], 0.0])
    norm = float(np.linalg.norm(horizontal))
    return horizontal / norm if norm > 1e-9 else np.array([1.0, 0.0, 0.0])


def _peaks(profile: np.ndarray, shifts: np.ndarray) -> list[int]:
    """Indices of the PEAKS highest local maxima of profile (S,) at least MIN_SHIFT away."""
    inner = np.arange(1, len(profile) - 1)
    is_peak = (profile[inner] >= profile[inner - 1]) & (profile[inner] >= profile[inner + 1])
    candidates = inner[is_peak & (np.abs(shifts[inner]) >= MIN_SHIFT) & (profile[inner] > 0)]
    return [int(i) for i in candidates[np.argsort(-profile[candidates], kind="stable")][:PEAKS]]


def search_corridor(
    source_points: np.ndarray,
    source_normals: np.ndarray,
    target_tree: KDTree,
    target_normals: np.ndarray,
    transform: np.ndarray,
    direction: np.ndarray,
    icp_radii: tuple[float, ...],
    icp_iterations: int,
) -> CorridorSearch:
    """Search along direction (3,) (unit, target frame) from transform (4, 4) for a better
    structure overlap of source_points (N, 3) (unit normals (N, 3)) with the target of
    target_tree (points tree.data (M, 3), unit normals (M, 3)); see the module."""
    transform = np.asarray(transform, np.float64)
    direction = np.asarray(direction, np.float64)
    source_upright = upright_points(source_points, source_normals)
    target_upright = upright_points(target_tree.data, target_normals)
    if len(source_upright) == 0 or len(target_upright) == 0:
        return CorridorSearch(transform, False, 0.0, 0.0, 0.0)
    fine = _TargetVoxels(target_upright, SCORE_VOXEL)
    before = fine.score(source_upright, transform)
    kept = CorridorSearch(transform, False, 0.0, before, before)
    shifts = np.arange(-SEARCH_RANGE, SEARCH_RANGE + 0.5 * SEARCH_STEP, SEARCH_STEP)
    offsets = np.arange(-LATERAL_RANGE, LATERAL_RANGE + 0.5 * LATERAL_STEP, LATERAL_STEP)
    across = _across(direction)
    coarse = _TargetVoxels(target_upright, PROFILE_VOXEL)
    aligned = apply_transform(source_upright, transform)
    grid = np.array(
        [
            [
                coarse.overlap(aligned + move, transform[:3, 3] + move)
                for move in (s * direction + o * across for o in offsets)
            ]
            for s in shifts
        ]
    )
    profile, best_offset = grid.max(axis=1), offsets[grid.argmax(axis=1)]
    source = np.asarray(source_points, np.float64)
    # The candidates are told apart on every CANDIDATE_STRIDE-th point (ICP's cost is its
    # queries); the winner is refined on all of them.
    sample = source[::CANDIDATE_STRIDE]
    for i in _peaks(profile, shifts):
        start = transform.copy()
        start[:3, 3] += shifts[i] * direction + best_offset[i] * across
        icp = point_to_plane_icp(
            sample, target_tree.data, start, icp_radii, icp_iterations, target_tree, target_normals
        )
        if icp.fitness <= 0.0:
            continue
        overlap = fine.score(source_upright, icp.transform)
        if overlap >= MIN_GAIN * before and overlap > kept.overlap:
            kept = CorridorSearch(icp.transform, True, float(shifts[i]), before, overlap)
    if kept.moved:
        icp = point_to_plane_icp(
            source,
            target_tree.data,
            kept.transform,
            icp_radii[-1:],
            icp_iterations,
            target_tree,
            target_normals,
        )
        if icp.fitness > 0.0:
            kept = CorridorSearch(
                icp.transform, True, kept.shift, before, fine.score(source_upright, icp.transform)
            )
    return kept
