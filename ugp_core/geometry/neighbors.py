"""Fixed-width radius neighbourhoods and nearest neighbours (scipy cKDTree).

Shapes: `queries (M, 3)`, `supports (N, 3)` float -> `(M, limit) int64` neighbour indices into
supports, nearest first, padded with the "shadow" index N (the model appends a zero feature row /
far-away point at index N). Radius is inclusive (d <= radius), matching query_ball_point and the
neighbour counts used by calibration.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

# Leaf size of the KD-trees: on the pyramid's queries (k ~ 50 within 4.25 voxels) 32 costs ~5%
# less CPU than scipy's default 16 (ugp_core/data/analytic_scan.py scans; 64 is no better).
KDTREE_LEAF_SIZE = 32


def build_kdtree(supports: np.ndarray) -> cKDTree:
    """KD-tree over supports (N, 3) float; built unbalanced because that is ~2x faster to build
    and query times on LiDAR-like clouds are the same."""
    # Imported here: scipy.spatial costs 0.15-0.45 s to import, which a process that never builds
    # a tree (`ugp --help`, the service before its first request) need not pay, and which
    # Registrar overlaps with its onnxruntime session start.
    from scipy.spatial import cKDTree

    supports = np.asarray(supports)
    if supports.ndim != 2 or supports.shape[1] != 3:
        raise ValueError(f"supports must have shape (N, 3), got {supports.shape}")
    return cKDTree(supports, leafsize=KDTREE_LEAF_SIZE, balanced_tree=False, compact_nodes=False)


def radius_neighbors_in_tree(
    tree: cKDTree, queries: np.ndarray, radius: float, limit: int
) -> np.ndarray:
    """radius_neighbors with a prebuilt tree (reuse one tree for several query sets).

    tree: over supports (N, 3); queries: (M, 3) float. Returns (M, limit) int64, pad = N.
    """
    if limit < 1:
        raise ValueError(f"limit must be >= 1, got {limit}")
    if not radius >= 0:
        raise ValueError(f"radius must be >= 0, got {radius}")
    queries = np.asarray(queries)
    if queries.ndim != 2 or queries.shape[1] != 3:
        raise ValueError(f"queries must have shape (M, 3), got {queries.shape}")
    num_supports = tree.n
    if num_supports == 0 or len(queries) == 0:
        return np.full((len(queries), limit), num_supports, dtype=np.int64)
    # query() excludes d == bound; nudging the bound up one ulp makes the radius inclusive.
    # Missing neighbours come back as index N, which is exactly the shadow-padding convention.
    _, indices = tree.query(
        queries,
        k=limit,
        distance_upper_bound=np.nextafter(float(radius), np.inf),
        workers=-1,
    )
    return np.asarray(indices, dtype=np.int64).reshape(len(queries), limit)


def radius_neighbors(
    queries: np.ndarray, supports: np.ndarray, radius: float, limit: int
) -> np.ndarray:
    """Indices of the supports within `radius` of each query, nearest first, at most `limit`.

    queries: (M, 3) float; supports: (N, 3) float; radius: metres; limit >= 1.
    Returns (M, limit) int64; entries past the last neighbour are N (shadow index).
    """
    return radius_neighbors_in_tree(build_kdtree(supports), queries, radius, limit)


def nearest_neighbor_in_tree(
    tree: cKDTree, queries: np.ndarray, search_radius: float | None = None
) -> np.ndarray:
    """nearest_neighbor with a prebuilt tree over supports (N >= 1, 3). Returns (M,) int64.

    search_radius: optional hint that most queries have a support within it; the tree walk is
    bounded by it (~20% faster on pyramid upsampling) and queries with none are searched again
    unbounded, so the result is the exact nearest either way.
    """
    if tree.n == 0:
        raise ValueError("nearest_neighbor needs at least one support point")
    queries = np.asarray(queries)
    if queries.ndim != 2 or queries.shape[1] != 3:
        raise ValueError(f"queries must have shape (M, 3), got {queries.shape}")
    if len(queries) == 0:
        return np.zeros(0, dtype=np.int64)
    bound = np.inf if search_radius is None else np.nextafter(float(search_radius), np.inf)
    _, indices = tree.query(queries, k=1, distance_upper_bound=bound, workers=-1)
    indices = np.asarray(indices, dtype=np.int64).reshape(len(queries))
    missing = indices == tree.n
    if missing.any():
        indices[missing] = tree.query(queries[missing], k=1, workers=-1)[1]
    return indices


def nearest_neighbor(queries: np.ndarray, supports: np.ndarray) -> np.ndarray:
    """Index of the nearest support of each query.

    queries: (M, 3) float; supports: (N, 3) float, N >= 1. Returns (M,) int64 in [0, N).
    """
    return nearest_neighbor_in_tree(build_kdtree(supports), queries)


def neighbor_counts_in_tree(tree: cKDTree, queries: np.ndarray, radius: float) -> np.ndarray:
    """Uncapped number of supports within `radius` (inclusive) of each query: (M,) int64."""
    queries = np.asarray(queries)
    if len(queries) == 0:
        return np.zeros(0, dtype=np.int64)
    counts = tree.query_ball_point(queries, float(radius), return_length=True, workers=-1)
    return np.asarray(counts, dtype=np.int64).reshape(len(queries))
