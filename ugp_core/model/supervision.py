"""Ground truth for training, from the ground-truth transform (numpy; GeoTransformer's targets).

Superpoint (node) correspondences: a pair of superpoints (i in source, j in target) overlaps when
some fine points of patch i, moved by the GT transform, lie within `matching_radius` of fine points
of patch j. Its overlap is GeoTransformer's
    overlap_ij = (share of patch-i points with a match in patch j
                  + share of patch-j points with a match in patch i) / 2,
over the points the patches keep (NodePartition.knn_indices). GeoTransformer first prunes pairs by
enclosing spheres and then compares every point pair; a KD-tree radius search over all fine points
gives the same overlaps without the quadratic step.

Point-matching targets: `num_fine_targets` pairs sampled among those with overlap >
positive_overlap, and for each the (K, L) boolean map of GT point pairs (< matching_radius).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ugp_core.config import LossConfig
from ugp_core.geometry import NodePartition, apply_transform
from ugp_core.preprocess import CloudInputs


@dataclass(frozen=True)
class PairSupervision:
    node_corr_indices: np.ndarray  # (C, 2) int64 [source superpoint, target superpoint]
    node_corr_overlaps: np.ndarray  # (C,) float32 in (0, 1]
    fine_node_corr: np.ndarray  # (B, 2) int64 sampled pairs with overlap > positive_overlap
    fine_point_matches: np.ndarray  # (B, K, L) bool GT point pairs within those patches


def _kept_points(partition: NodePartition, num_points: int) -> np.ndarray:
    """(N,) bool: the point is one of the (at most K) points its node's patch keeps."""
    kept = np.zeros(num_points, dtype=bool)
    kept[partition.knn_indices[partition.knn_masks]] = True
    return kept


def ground_truth_node_correspondences(
    src_points: np.ndarray,
    tgt_points: np.ndarray,
    src_partition: NodePartition,
    tgt_partition: NodePartition,
    transform: np.ndarray,
    matching_radius: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Overlapping superpoint pairs.

    src_points (N1, 3), tgt_points (M1, 3) float32: fine points partitioned by src/tgt_partition;
    transform (4, 4): tgt ~= T @ src. Returns (indices (C, 2) int64 [src node, tgt node] sorted
    by src then tgt node, overlaps (C,) float32 > 0).
    """
    num_tgt_nodes = len(tgt_partition.node_masks)
    src_moved = apply_transform(src_points.astype(np.float64), np.asarray(transform, np.float64))
    pairs = cKDTree(src_moved).sparse_distance_matrix(
        cKDTree(tgt_points.astype(np.float64)), matching_radius, output_type="ndarray"
    )
    src_idx = pairs["i"].astype(np.int64)
    tgt_idx = pairs["j"].astype(np.int64)
    keep = (
        (pairs["v"] < matching_radius)
        & _kept_points(src_partition, len(src_points))[src_idx]
        & _kept_points(tgt_partition, len(tgt_points))[tgt_idx]
    )
    src_idx, tgt_idx = src_idx[keep], tgt_idx[keep]
    src_node = src_partition.point_to_node[src_idx]
    tgt_node = tgt_partition.point_to_node[tgt_idx]
    keys = src_node * num_tgt_nodes + tgt_node

    # A point counts once per node pair however many partners it has.
    src_keys = np.unique(np.stack([keys, src_idx], axis=1), axis=0)[:, 0]
    tgt_keys = np.unique(np.stack([keys, tgt_idx], axis=1), axis=0)[:, 0]
    pair_keys, src_counts = np.unique(src_keys, return_counts=True)
    tgt_pair_keys, tgt_counts = np.unique(tgt_keys, return_counts=True)
    # Every overlapping pair has >= 1 point on each side, so both key sets are the same.
    assert np.array_equal(pair_keys, tgt_pair_keys)

    src_patch_sizes = src_partition.knn_masks.sum(axis=1)
    tgt_patch_sizes = tgt_partition.knn_masks.sum(axis=1)
    pair_src, pair_tgt = np.divmod(pair_keys, num_tgt_nodes)
    overlaps = (src_counts / src_patch_sizes[pair_src] + tgt_counts / tgt_patch_sizes[pair_tgt]) / 2
    return np.stack([pair_src, pair_tgt], axis=1).astype(np.int64), overlaps.astype(np.float32)


def ground_truth_point_matches(
    src_knn_points: np.ndarray,
    tgt_knn_points: np.ndarray,
    src_knn_masks: np.ndarray,
    tgt_knn_masks: np.ndarray,
    transform: np.ndarray,
    matching_radius: float,
) -> np.ndarray:
    """(B, K, L) bool: patch point pairs closer than matching_radius under the GT transform.

    src_knn_points (B, K, 3), tgt_knn_points (B, L, 3) float; masks (B, K), (B, L) bool.
    """
    moved = apply_transform(
        src_knn_points.reshape(-1, 3).astype(np.float64), np.asarray(transform, np.float64)
    ).reshape(src_knn_points.shape)
    diff = moved[:, :, None, :] - tgt_knn_points[:, None, :, :].astype(np.float64)
    close = np.einsum("bklc,bklc->bkl", diff, diff) < matching_radius**2
    return close & src_knn_masks[:, :, None] & tgt_knn_masks[:, None, :]


def _patch_points(points: np.ndarray, partition: NodePartition, nodes: np.ndarray) -> np.ndarray:
    """(B, K, 3) float32 points of the patches of `nodes` (B,); padding rows are zeros."""
    padded = np.concatenate([points, np.zeros((1, 3), dtype=points.dtype)], axis=0)
    return padded[partition.knn_indices[nodes]]


def build_pair_supervision(
    src: CloudInputs,
    tgt: CloudInputs,
    transform: np.ndarray,
    config: LossConfig,
    rng: np.random.Generator,
) -> PairSupervision:
    """All training targets of one pair; transform (4, 4): tgt ~= T @ src; rng samples the
    point-matching targets (GeoTransformer samples them randomly each iteration)."""
    indices, overlaps = ground_truth_node_correspondences(
        src.fine_points,
        tgt.fine_points,
        src.partition,
        tgt.partition,
        transform,
        config.matching_radius,
    )
    positives = np.flatnonzero(overlaps > config.positive_overlap)
    if len(positives) > config.num_fine_targets:
        positives = np.sort(rng.choice(positives, config.num_fine_targets, replace=False))
    fine_node_corr = indices[positives]
    src_nodes, tgt_nodes = fine_node_corr[:, 0], fine_node_corr[:, 1]
    matches = ground_truth_point_matches(
        _patch_points(src.fine_points, src.partition, src_nodes),
        _patch_points(tgt.fine_points, tgt.partition, tgt_nodes),
        src.partition.knn_masks[src_nodes],
        tgt.partition.knn_masks[tgt_nodes],
        transform,
        config.matching_radius,
    )
    return PairSupervision(
        node_corr_indices=indices,
        node_corr_overlaps=overlaps,
        fine_node_corr=fine_node_corr,
        fine_point_matches=matches,
    )
