"""ugp_core.geometry.kdtree.KDTree: the neighbours of scipy's cKDTree (an independent
implementation) with its conventions, and a process that queried it can still fork."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from ugp_core.geometry import kdtree
from ugp_core.geometry.kdtree import KDTree


@settings(derandomize=True, max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    num_points=st.integers(1, 300),
    k=st.integers(1, 40),
    bound=st.sampled_from([np.inf, 0.05, 0.3, 1.0]),
    as_float32=st.booleans(),
)
def test_queries_equal_ckdtree(seed, num_points, k, bound, as_float32):
    rng = np.random.default_rng(seed)
    # On a coarse lattice half the time, so that equal distances (ties) occur.
    points = rng.uniform(-1, 1, (num_points, 3))
    if seed % 2:
        points = np.round(points * 4) / 4
    queries = rng.uniform(-1.2, 1.2, (57, 3))
    if as_float32:
        points, queries = points.astype(np.float32), queries.astype(np.float32)
    distances, indices = KDTree(points).query(queries, k=k, distance_upper_bound=bound)
    expected_distances, expected_indices = cKDTree(points).query(
        queries, k=k, distance_upper_bound=bound
    )
    assert indices.dtype == np.int64 and indices.shape == expected_indices.shape
    np.testing.assert_allclose(distances, expected_distances, rtol=0, atol=1e-12)
    n = len(points)
    for query, row, expected_row, row_distances in zip(
        queries,
        indices.reshape(len(queries), k),
        expected_indices.reshape(len(queries), k),
        distances.reshape(len(queries), k),
        strict=True,
    ):
        found = np.isfinite(row_distances)
        # Missing neighbours (beyond the bound, or beyond the last point) are index n in both.
        assert (row[~found] == n).all() and (expected_row[~found] == n).all()
        if not found.any():
            continue
        # Each index is a point at its distance; among points equally far from the query either
        # order is right, and at the last distance either choice.
        where = np.linalg.norm(points[row[found]].astype(np.float64) - query, axis=1)
        np.testing.assert_allclose(where, row_distances[found], rtol=0, atol=1e-6)
        inside = row_distances < row_distances[found].max()
        assert set(row[inside].tolist()) == set(expected_row[inside].tolist())


def test_empty_trees_and_queries_keep_the_conventions():
    distances, indices = KDTree(np.zeros((0, 3))).query(np.ones((4, 3)), k=3)
    assert distances.shape == (4, 3) and np.isinf(distances).all()
    assert indices.dtype == np.int64 and (indices == 0).all()
    distances, indices = KDTree(np.ones((5, 3))).query(np.zeros((0, 3)), k=1)
    assert distances.shape == (0,) and indices.shape == (0,)


def test_bad_shapes_are_refused():
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        KDTree(np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"\(M, 3\)"):
        KDTree(np.zeros((4, 3))).query(np.zeros(3))
    with pytest.raises(ValueError, match="k must be"):
        KDTree(np.zeros((4, 3))).query(np.zeros((1, 3)), k=0)


FORK_AFTER_QUERY = """
import os, sys
import numpy as np
from ugp_core.geometry import kdtree
from ugp_core.geometry.kdtree import KDTree
points = np.random.default_rng(0).uniform(-50, 50, (200_000, 3))
KDTree(points).query(points, k=8)
print(os.environ.get("OMP_NUM_THREADS"), flush=True)
child = os.fork()
if child == 0:
    KDTree(points).query(points, k=8)
    os._exit(0)
_, status = os.waitpid(child, 0)
sys.exit(os.waitstatus_to_exitcode(status))
"""


@pytest.mark.parametrize("omp_num_threads", [None, "7"])
def test_a_process_that_queried_can_fork_and_query_again(omp_num_threads):
    """The child of a fork queries too (a GNU OpenMP thread pool made in the parent would leave
    it waiting forever); the caller's OMP_NUM_THREADS is as it was (torch reads it later)."""
    env = {k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"}
    if omp_num_threads is not None:
        env["OMP_NUM_THREADS"] = omp_num_threads
    done = subprocess.run(
        [sys.executable, "-c", FORK_AFTER_QUERY],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == str(omp_num_threads)


def test_queries_split_over_threads_equal_one_query(monkeypatch):
    """Large query sets run in slices on several threads (as many as the CPUs): the same result
    as one pykdtree query, in the queries' order, on any host."""
    monkeypatch.setattr(kdtree, "available_cpus", lambda: 3)
    rng = np.random.default_rng(5)
    points = rng.uniform(-20, 20, (5000, 3))
    queries = rng.uniform(-22, 22, (3 * kdtree.MIN_QUERIES_PER_THREAD + 7, 3))
    tree = KDTree(points)
    distances, indices = tree.query(queries, k=6, distance_upper_bound=2.0)
    expected_distances, expected_indices = cKDTree(points).query(
        queries, k=6, distance_upper_bound=2.0
    )
    np.testing.assert_allclose(distances, expected_distances, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(indices, expected_indices)  # random points: no ties
