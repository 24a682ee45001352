"""Dense point correspondences from the per-patch matching matrices (GeoTransformer-style).

For each superpoint correspondence b, the Sinkhorn output (dustbin removed) scores every point of
the source patch against every point of the target patch. A point pair is kept when it is among
the top-k of its row and (mutual) / or (union) of its column, and its score exceeds a confidence
threshold. Ties share a rank (top-k keeps every entry that fewer than k others beat).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Correspondences:
    """A flat list of C point correspondences.

    src_points: (C, 3) float32, in the source frame; tgt_points: (C, 3) float32, in the target
    frame; scores: (C,) float32 matching confidence; patch_index: (C,) int64, the superpoint
    correspondence (patch pair) each point pair was extracted from.
    """

    src_points: np.ndarray
    tgt_points: np.ndarray
    scores: np.ndarray
    patch_index: np.ndarray

    def __len__(self) -> int:
        return int(self.scores.shape[0])


def _ranks_in_groups(groups: np.ndarray, scores: np.ndarray) -> np.ndarray:
    """For each of n candidates, how many candidates of its group score strictly higher.

    groups: (n,) int64 group ids in [0, 2^31); scores: (n,) float32, not NaN. Returns (n,)
    int64."""
    # One int64 key per candidate orders by group, then by falling score: flipping the other
    # bits of a negative float32 makes its bit pattern, read as an int32, rise with its value.
    # One argsort of the key is ~6x faster than np.lexsort((-scores, groups)) at 20k candidates;
    # equal scores may come in either order, and each run of them takes the rank of its first
    # place below, so the ranks are the same.
    bits = np.ascontiguousarray(scores, dtype=np.float32).view(np.int32)
    rising = (bits ^ ((bits >> 31) & 0x7FFFFFFF)).astype(np.int64)
    order = np.argsort(groups.astype(np.int64) * 2**32 + (2**31 - 1 - rising))
    sorted_groups, sorted_scores = groups[order], scores[order]
    position = np.arange(len(order))
    group_start = np.r_[True, sorted_groups[1:] != sorted_groups[:-1]]
    value_start = group_start | np.r_[True, sorted_scores[1:] != sorted_scores[:-1]]
    # Each run of equal scores ranks at its first position; each group counts from its start.
    rank = np.maximum.accumulate(np.where(value_start, position, 0))
    rank -= np.maximum.accumulate(np.where(group_start, position, 0))
    ranks = np.empty_like(rank)
    ranks[order] = rank
    return ranks


def select_point_pairs(
    matching_scores: np.ndarray,
    src_knn_masks: np.ndarray,
    tgt_knn_masks: np.ndarray,
    k: int = 2,
    threshold: float = 0.05,
    mutual: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The selection of extract_point_correspondences, as indices: (patch, source point, target
    point) (C,) int64 each, ordered by (patch, source point, target point), and their (C,)
    float32 scores. matching_scores: (B, K, L); src_knn_masks: (B, K) bool, tgt_knn_masks:
    (B, L) bool."""
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    src_knn_masks = np.asarray(src_knn_masks, dtype=bool)
    tgt_knn_masks = np.asarray(tgt_knn_masks, dtype=bool)
    scores = np.asarray(matching_scores, dtype=np.float32)
    _, num_src, num_tgt = scores.shape
    # Whatever outranks a pair above the threshold is above it too, so ranks among the entries
    # above the threshold are ranks in the whole row / column: a few per row (Sinkhorn rows sum
    # to 1) instead of k passes over the (B, K, L) scores per direction.
    above = (scores > threshold) & src_knn_masks[:, :, None] & tgt_knn_masks[:, None, :]
    # flatnonzero and two divmods: the (patch, row, column) of np.nonzero in the same order, ~8x
    # faster on a (79, 61, 60) batch.
    flat = np.flatnonzero(above)
    patch, within = np.divmod(flat, num_src * num_tgt)
    src_idx, tgt_idx = np.divmod(within, num_tgt)
    candidate_scores = scores.reshape(-1)[flat]
    in_row = _ranks_in_groups(patch * num_src + src_idx, candidate_scores) < k
    in_col = _ranks_in_groups(patch * num_tgt + tgt_idx, candidate_scores) < k
    keep = (in_row & in_col) if mutual else (in_row | in_col)
    return (
        patch[keep].astype(np.int64),
        src_idx[keep].astype(np.int64),
        tgt_idx[keep].astype(np.int64),
        candidate_scores[keep],
    )


def extract_point_correspondences(
    src_knn_points: np.ndarray,
    tgt_knn_points: np.ndarray,
    src_knn_masks: np.ndarray,
    tgt_knn_masks: np.ndarray,
    matching_scores: np.ndarray,
    k: int = 2,
    threshold: float = 0.05,
    mutual: bool = True,
) -> Correspondences:
    """Select confident point pairs in every patch pair.

    src_knn_points: (B, K, 3) float, points of the source patch of each superpoint correspondence;
    tgt_knn_points: (B, L, 3) float; src_knn_masks: (B, K) bool, tgt_knn_masks: (B, L) bool
    (False = padding); matching_scores: (B, K, L) float, matching probabilities (exp of the
    Sinkhorn output, dustbin row/column removed).
    A valid pair (i, j) of patch pair b is selected when its score is > threshold and fewer than
    k valid entries of row i (and, mutual=True, / or, mutual=False, of column j) score strictly
    higher; padding never counts.
    Returns Correspondences ordered by (patch, source point, target point); patch_index is b.
    """
    patch, src_idx, tgt_idx, scores = select_point_pairs(
        matching_scores, src_knn_masks, tgt_knn_masks, k, threshold, mutual
    )
    return Correspondences(
        src_points=np.asarray(src_knn_points, dtype=np.float32)[patch, src_idx],
        tgt_points=np.asarray(tgt_knn_points, dtype=np.float32)[patch, tgt_idx],
        scores=scores,
        patch_index=patch,
    )
