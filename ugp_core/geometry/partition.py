"""Point-to-node partition: group fine points into patches around superpoints (nodes).

Shapes: `points (N, 3)`, `nodes (M, 3)` float ->
    point_to_node (N,) int64     index of each point's nearest node
    node_masks    (M,) bool      node owns at least one point
    knn_indices   (M, K) int64   the node's owned points, nearest to the node first, at most K,
                                 padded with N (shadow index)
    knn_masks     (M, K) bool    True on real (non-padding) entries
with K = max_points_per_node.

Semantics follow GeoTransformer's point_to_node_partition (each point belongs to its nearest node;
a node's patch is its nearest owned points), with one difference: GeoTransformer takes the node's
K nearest points overall and masks out those it does not own, so a patch can be shorter than K
even when the node owns more than K points; here a node keeps its K nearest OWNED points, which is
never a worse patch and has a simpler contract. Distance ties keep the lower point index first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .neighbors import nearest_neighbor


@dataclass(frozen=True)
class NodePartition:
    point_to_node: np.ndarray  # (N,) int64 nearest node of each point
    node_masks: np.ndarray  # (M,) bool node owns >= 1 point
    knn_indices: np.ndarray  # (M, K) int64 up to K owned points, nearest first, pad = N
    knn_masks: np.ndarray  # (M, K) bool


def point_to_node_partition(
    points: np.ndarray, nodes: np.ndarray, max_points_per_node: int
) -> NodePartition:
    """Partition points (N, 3) among nodes (M >= 1, 3); see the module docstring for outputs."""
    if max_points_per_node < 1:
        raise ValueError(f"max_points_per_node must be >= 1, got {max_points_per_node}")
    points = np.asarray(points)
    nodes = np.asarray(nodes)
    num_points, num_nodes = len(points), len(nodes)
    point_to_node = nearest_neighbor(points, nodes)
    offsets = points.astype(np.float64) - nodes[point_to_node].astype(np.float64)
    sq_dist = np.einsum("ij,ij->i", offsets, offsets)
    # Sort by (node, distance); lexsort is stable, so distance ties keep point-index order.
    order = np.lexsort((sq_dist, point_to_node))
    sorted_nodes = point_to_node[order]
    counts = np.bincount(point_to_node, minlength=num_nodes)
    group_starts = np.cumsum(counts) - counts
    rank = np.arange(num_points) - group_starts[sorted_nodes]
    keep = rank < max_points_per_node
    knn_indices = np.full((num_nodes, max_points_per_node), num_points, dtype=np.int64)
    knn_indices[sorted_nodes[keep], rank[keep]] = order[keep]
    return NodePartition(
        point_to_node=point_to_node,
        node_masks=counts > 0,
        knn_indices=knn_indices,
        knn_masks=knn_indices < num_points,
    )
