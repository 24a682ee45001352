"""Fixed-width radius neighbourhoods and nearest neighbours (on ugp_core.geometry.kdtree).

Shapes: `queries (M, 3)`, `supports (N, 3)` float -> `(M, limit) int64` neighbour indices into
supports, nearest first, padded with the "shadow" index N (the model appends a zero feature row /
far-away point at index N). Radius is inclusive (d <= radius), matching the neighbour counts used
by calibration.
"""

from __future__ import annotations

import numpy as np

from ugp_core.geometry.kdtree import KDTree

# neighbor_counts_in_tree's first k: above every stage's neighbour limit, so that one query
# answers almost every point.
_FIRST_COUNT_K = 64


def radius_neighbors_in_tree(
    tree: KDTree, queries: np.ndarray, radius: float, limit: int
) -> np.ndarray:
    """radius_neighbors with a prebuilt tree (reuse one tree for several query sets).

    tree: over supports (N, 3); queries: (M, 3) float. Returns (M, limit) int64, pad = N.
    """
    if limit < 1:
        raise ValueError(f"limit must be >= 1, got {limit}")
    if not radius >= 0:
        raise ValueError(f"radius must be >= 0, got {radius}")
    # query() excludes d == bound; nudging the bound up one ulp makes the radius inclusive.
    # Missing neighbours (an empty tree's too) come back as index N, which is exactly the
    # shadow-padding convention; query() checks the queries' shape.
    bound = np.nextafter(float(radius), np.inf)
    _, indices = tree.query(queries, k=limit, distance_upper_bound=bound)
    return indices.reshape(-1, limit)


def radius_neighbors(
    queries: np.ndarray, supports: np.ndarray, radius: float, limit: int
) -> np.ndarray:
    """Indices of the supports within `radius` of each query, nearest first, at most `limit`.

    queries: (M, 3) float; supports: (N, 3) float; radius: metres; limit >= 1.
    Returns (M, limit) int64; entries past the last neighbour are N (shadow index).
    """
    return radius_neighbors_in_tree(KDTree(supports), queries, radius, limit)


def nearest_neighbor_in_tree(
    tree: KDTree, queries: np.ndarray, search_radius: float | None = None
) -> np.ndarray:
    """nearest_neighbor with a prebuilt tree over supports (N >= 1, 3). Returns (M,) int64.

    search_radius: optional hint that most queries have a support within it; the tree walk is
    bounded by it (~20% faster on pyramid upsampling) and queries with none are searched again
    unbounded, so the result is the exact nearest either way.
    """
    if tree.n == 0:
        raise ValueError("nearest_neighbor needs at least one support point")
    queries = np.asarray(queries)
    bound = np.inf if search_radius is None else np.nextafter(float(search_radius), np.inf)
    _, indices = tree.query(queries, k=1, distance_upper_bound=bound)
    missing = indices == tree.n
    if missing.any():
        indices[missing] = tree.query(queries[missing], k=1)[1]
    return indices


def nearest_neighbor(queries: np.ndarray, supports: np.ndarray) -> np.ndarray:
    """Index of the nearest support of each query.

    queries: (M, 3) float; supports: (N, 3) float, N >= 1. Returns (M,) int64 in [0, N).
    """
    return nearest_neighbor_in_tree(KDTree(supports), queries)


def neighbor_counts_in_tree(tree: KDTree, queries: np.ndarray, radius: float) -> np.ndarray:
    """Uncapped number of supports within `radius` (inclusive) of each query: (M,) int64."""
    queries = np.asarray(queries)
    counts = np.zeros(len(queries), dtype=np.int64)
    bound = np.nextafter(float(radius), np.inf)
    # A k-nearest query counts up to k; the queries it fills up are asked again with twice k.
    pending, k = np.arange(len(queries)), _FIRST_COUNT_K
    while len(pending) and tree.n:
        k = min(k, tree.n)
        _, indices = tree.query(queries[pending], k=k, distance_upper_bound=bound)
        found = (indices.reshape(len(pending), k) < tree.n).sum(axis=1)
        counts[pending] = found
        if k == tree.n:
            break
        pending, k = pending[found == k], 2 * k
    return counts
