"""Dense point correspondences from the per-patch matching matrices (GeoTransformer-style).

For each superpoint correspondence b, the Sinkhorn output (dustbin removed) scores every point of
the source patch against every point of the target patch. A point pair is kept when it is among
the top-k of its row and (mutual) / or (union) of its column, and its score exceeds a confidence
threshold.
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


def _topk_mask(scores: np.ndarray, k: int, axis: int) -> np.ndarray:
    """Bool mask of the k largest entries along `axis` (k capped at that axis' length).

    k rounds of argmax, each masking its winner: for the k = 2-3 of point matching this is several
    times faster than an argpartition over every row (ties go to the lower index)."""
    length = scores.shape[axis]
    mask = np.zeros(scores.shape, dtype=bool)
    if length == 0 or scores.size == 0:
        return mask
    remaining = scores.astype(np.float32, copy=True)
    for _ in range(min(k, length)):
        winner = np.expand_dims(np.argmax(remaining, axis=axis), axis)
        np.put_along_axis(mask, winner, True, axis=axis)
        np.put_along_axis(remaining, winner, -np.inf, axis=axis)
    return mask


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
    Padded entries are zeroed before the top-k so padding never takes a top-k slot. A pair is
    selected when it is in the top-k of its row and (mutual=True) / or (mutual=False) in the top-k
    of its column, and its score is > threshold.
    Returns Correspondences ordered by (patch, source point, target point); patch_index is b.
    """
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    src_knn_masks = np.asarray(src_knn_masks, dtype=bool)
    tgt_knn_masks = np.asarray(tgt_knn_masks, dtype=bool)
    pair_masks = src_knn_masks[:, :, None] & tgt_knn_masks[:, None, :]
    scores = np.where(pair_masks, np.asarray(matching_scores, dtype=np.float32), np.float32(0.0))

    row_top = _topk_mask(scores, k, axis=2)
    col_top = _topk_mask(scores, k, axis=1)
    selected = (row_top & col_top) if mutual else (row_top | col_top)
    selected &= (scores > threshold) & pair_masks

    patch, src_idx, tgt_idx = np.nonzero(selected)
    return Correspondences(
        src_points=np.asarray(src_knn_points, dtype=np.float32)[patch, src_idx],
        tgt_points=np.asarray(tgt_knn_points, dtype=np.float32)[patch, tgt_idx],
        scores=scores[patch, src_idx, tgt_idx],
        patch_index=patch.astype(np.int64),
    )
