"""Voxel-grid subsampling: one output point (the mean) per occupied voxel.

Shapes: `points (N, 3) float32` -> `(M, 3) float32`, M <= N, M = number of occupied voxels.

Voxel (i, j, k) of a point p is floor(p / voxel_size) (a grid anchored at the origin, so the same
scene voxelises the same way whatever the cloud's extent). Output rows are ordered by voxel key
(lexicographic in (i, j, k)), which makes the result independent of the input point order up to
float rounding of the sums. Sums are accumulated in float64 so that means of thousands of points
far from the origin (hundreds of metres) stay exact to float32 precision.
"""

from __future__ import annotations

import numpy as np

# Packed keys use three fields in one int64; beyond this many cells the product would overflow and
# the (slower) row-wise unique is used instead.
_MAX_PACKED_CELLS = 2**62


def _as_points(points: np.ndarray, name: str = "points") -> np.ndarray:
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {points.shape}")
    return points


def voxel_keys(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """Integer voxel coordinates of each point.

    points: (N, 3) float; returns (N, 3) int64 = floor(points / voxel_size) (computed in float64).
    """
    if not voxel_size > 0:
        raise ValueError(f"voxel_size must be > 0, got {voxel_size}")
    points = _as_points(points)
    return np.floor(points.astype(np.float64) / voxel_size).astype(np.int64)


def _group_order(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Permutation sorting points by voxel key, and the start of each voxel's run in it.

    keys: (N, 3) int64, N >= 1 -> (order (N,) int64, starts (M,) int64).
    """
    low = keys.min(axis=0)
    shifted = keys - low
    extent = shifted.max(axis=0) + 1
    if float(extent[0]) * float(extent[1]) * float(extent[2]) < _MAX_PACKED_CELLS:
        packed = (shifted[:, 0] * extent[1] + shifted[:, 1]) * extent[2] + shifted[:, 2]
        # Unstable quicksort (SIMD in numpy >= 2) is ~1.3x faster than a stable sort; order
        # within a voxel only changes the float64 summation order.
        order = np.argsort(packed)
        sorted_packed = packed[order]
        changes = sorted_packed[1:] != sorted_packed[:-1]
    else:
        order = np.lexsort((shifted[:, 2], shifted[:, 1], shifted[:, 0]))
        sorted_keys = shifted[order]
        changes = np.any(sorted_keys[1:] != sorted_keys[:-1], axis=1)
    starts = np.concatenate(([0], np.flatnonzero(changes) + 1))
    return order, starts


def grid_subsample(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """Mean of the points in each occupied voxel, ordered by voxel key.

    points: (N, 3) float32 (any float accepted); voxel_size: metres, > 0.
    Returns (M, 3) float32, M = number of occupied voxels (0 for an empty input).
    """
    points = _as_points(points)
    keys = voxel_keys(points, voxel_size)
    if len(points) == 0:
        return np.zeros((0, 3), dtype=np.float32)
    order, starts = _group_order(keys)
    sums = np.add.reduceat(points[order].astype(np.float64), starts, axis=0)
    counts = np.diff(np.append(starts, len(points)))
    return (sums / counts[:, None]).astype(np.float32)
