"""point_to_node_partition equals a naive loop (nearest node; K nearest owned points; masks)."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ugp_core.geometry import point_to_node_partition

SETTINGS = settings(derandomize=True, max_examples=40, deadline=None)


@SETTINGS
@given(
    seed=st.integers(0, 2**31),
    num_points=st.integers(1, 400),
    num_nodes=st.integers(1, 40),
    k=st.integers(1, 30),
)
def test_matches_naive_loop(seed, num_points, num_nodes, k):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-10, 10, (num_points, 3)).astype(np.float32)
    nodes = rng.uniform(-10, 10, (num_nodes, 3)).astype(np.float32)
    partition = point_to_node_partition(points, nodes, k)

    dists = np.linalg.norm(points[:, None].astype(np.float64) - nodes[None], axis=2)
    expected_owner = dists.argmin(axis=1)
    np.testing.assert_array_equal(partition.point_to_node, expected_owner)
    assert partition.point_to_node.dtype == np.int64
    assert partition.knn_indices.shape == (num_nodes, k) and partition.knn_indices.dtype == np.int64
    assert partition.knn_masks.shape == (num_nodes, k) and partition.knn_masks.dtype == bool
    for node in range(num_nodes):
        owned = [i for i in range(num_points) if expected_owner[i] == node]
        owned.sort(key=lambda i: (dists[i, node], i))
        kept = owned[:k]
        expected_row = kept + [num_points] * (k - len(kept))
        np.testing.assert_array_equal(partition.knn_indices[node], expected_row)
        np.testing.assert_array_equal(partition.knn_masks[node], np.arange(k) < len(kept))
        assert partition.node_masks[node] == (len(owned) > 0)


def test_node_without_points_is_masked_out():
    points = np.array([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]], dtype=np.float32)
    nodes = np.array([[0, 0, 0], [50, 0, 0]], dtype=np.float32)
    partition = point_to_node_partition(points, nodes, 2)
    np.testing.assert_array_equal(partition.node_masks, [True, False])
    np.testing.assert_array_equal(partition.knn_indices, [[0, 1], [3, 3]])
    np.testing.assert_array_equal(partition.knn_masks, [[True, True], [False, False]])
