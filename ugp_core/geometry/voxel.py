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
# the (slower) three-column lexsort is used instead.
_MAX_PACKED_CELLS = 2**62


def _as_points(points: np.ndarray, name: str = "points") -> np.ndarray:
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {points.shape}")
    return points


def _voxel_key_columns(points: np.ndarray, voxel_size: float) -> list[np.ndarray]:
    """floor(points / voxel_size) per axis (float64 division), shifted to start at 0.

    points: (N >= 1, 3) float -> three (N,) int64 columns. Works column by column because numpy
    reductions along axis 0 of an (N, 3) array are ~5x slower than over a contiguous column.
    """
    columns = []
    for axis in range(3):
        column = np.floor(points[:, axis].astype(np.float64) / voxel_size).astype(np.int64)
        column -= column.min()
        columns.append(column)
    return columns


def _group_order(columns: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Permutation sorting points by voxel key, and the start of each voxel's run in it.

    columns: three (N,) int64 non-negative key columns, N >= 1 -> (order (N,), starts (M,)) int64.
    """
    extent = [int(column.max()) + 1 for column in columns]
    if extent[0] * extent[1] * extent[2] < _MAX_PACKED_CELLS:
        packed = (columns[0] * extent[1] + columns[1]) * extent[2] + columns[2]
        # Unstable quicksort (SIMD in numpy >= 2) is ~1.3x faster than a stable sort; order
        # within a voxel only changes the float64 summation order.
        order = np.argsort(packed)
        sorted_packed = packed[order]
        changes = sorted_packed[1:] != sorted_packed[:-1]
    else:
        order = np.lexsort(columns[::-1])
        changes = np.zeros(len(order) - 1, dtype=bool)
        for column in columns:
            sorted_column = column[order]
            changes |= sorted_column[1:] != sorted_column[:-1]
    starts = np.concatenate(([0], np.flatnonzero(changes) + 1))
    return order, starts


def grid_subsample(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """Mean of the points in each occupied voxel, ordered by voxel key.

    points: (N, 3) float32 (any float accepted); voxel_size: metres, > 0.
    Returns (M, 3) float32, M = number of occupied voxels (0 for an empty input).
    """
    if not voxel_size > 0:
        raise ValueError(f"voxel_size must be > 0, got {voxel_size}")
    points = _as_points(points)
    if len(points) == 0:
        return np.zeros((0, 3), dtype=np.float32)
    order, starts = _group_order(_voxel_key_columns(points, voxel_size))
    sums = np.add.reduceat(points[order].astype(np.float64), starts, axis=0)
    counts = np.diff(np.append(starts, len(points)))
    return (sums / counts[:, None]).astype(np.float32)
