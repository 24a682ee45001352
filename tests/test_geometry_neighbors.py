"""radius_neighbors / nearest_neighbor equal a brute-force search."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ugp_core.geometry import (
    KDTree,
    nearest_neighbor,
    nearest_neighbor_in_tree,
    radius_neighbors,
)

SETTINGS = settings(derandomize=True, max_examples=40, deadline=None)


def check_against_brute_force(queries, supports, radius, limit):
    result = radius_neighbors(queries, supports, radius, limit)
    n = len(supports)
    assert result.shape == (len(queries), limit) and result.dtype == np.int64
    dists = np.linalg.norm(
        queries[:, None].astype(np.float64) - supports[None].astype(np.float64), axis=2
    )
    for q in range(len(queries)):
        within = np.sort(dists[q][dists[q] <= radius])
        num_valid = min(len(within), limit)
        row = result[q]
        # Valid entries first, then only the shadow index N.
        assert np.all(row[num_valid:] == n)
        valid = row[:num_valid]
        assert np.all(valid < n) and len(np.unique(valid)) == num_valid
        # Same distances as the brute-force nearest-first list (this ignores only tie order).
        np.testing.assert_allclose(dists[q, valid], within[:num_valid], rtol=0, atol=1e-9)
        if len(within) <= limit:
            assert set(valid) == set(np.flatnonzero(dists[q] <= radius))


@SETTINGS
@given(
    seed=st.integers(0, 2**31),
    num_queries=st.integers(1, 60),
    num_supports=st.integers(1, 300),
    radius=st.floats(0.05, 3.0),
    limit=st.integers(1, 40),
)
def test_matches_brute_force(seed, num_queries, num_supports, radius, limit):
    rng = np.random.default_rng(seed)
    supports = rng.uniform(-2, 2, (num_supports, 3)).astype(np.float32)
    queries = rng.uniform(-2.5, 2.5, (num_queries, 3)).astype(np.float32)
    check_against_brute_force(queries, supports, radius, limit)


@SETTINGS
@given(seed=st.integers(0, 2**31), limit=st.integers(1, 12))
def test_matches_brute_force_with_ties(seed, limit):
    # Integer lattice: many equal distances and neighbours exactly at the (inclusive) radius.
    rng = np.random.default_rng(seed)
    supports = rng.integers(-3, 4, (80, 3)).astype(np.float32)
    queries = rng.integers(-3, 4, (20, 3)).astype(np.float32)
    check_against_brute_force(queries, supports, 2.0, limit)


def test_radius_is_inclusive():
    supports = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], dtype=np.float32)
    result = radius_neighbors(supports[:1], supports, 1.0, 3)
    np.testing.assert_array_equal(result, [[0, 1, 3]])


def test_empty_supports_are_all_padding():
    result = radius_neighbors(np.zeros((4, 3), np.float32), np.zeros((0, 3), np.float32), 1.0, 5)
    np.testing.assert_array_equal(result, np.zeros((4, 5)))


@SETTINGS
@given(
    seed=st.integers(0, 2**31), num_queries=st.integers(1, 100), num_supports=st.integers(1, 200)
)
def test_nearest_neighbor_is_the_true_nearest(seed, num_queries, num_supports):
    rng = np.random.default_rng(seed)
    supports = rng.normal(size=(num_supports, 3)).astype(np.float32)
    queries = rng.normal(size=(num_queries, 3)).astype(np.float32)
    result = nearest_neighbor(queries, supports)
    dists = np.linalg.norm(queries[:, None].astype(np.float64) - supports[None], axis=2)
    assert result.dtype == np.int64
    np.testing.assert_allclose(dists[np.arange(num_queries), result], dists.min(axis=1), atol=1e-9)


@SETTINGS
@given(seed=st.integers(0, 2**31), search_radius=st.sampled_from([1e-3, 0.3, 1.0, 10.0]))
def test_bounded_nearest_neighbor_is_still_exact(seed, search_radius):
    # Queries with no support within the hint fall back to an unbounded search.
    rng = np.random.default_rng(seed)
    supports = rng.normal(size=(50, 3)).astype(np.float32)
    queries = rng.normal(scale=2.0, size=(80, 3)).astype(np.float32)
    result = nearest_neighbor_in_tree(KDTree(supports), queries, search_radius)
    np.testing.assert_array_equal(result, nearest_neighbor(queries, supports))
