"""Coarse matching: superpoint correspondences from superpoint features (GeoTransformer).

Scores are the Gaussian correlation exp(-||f_i - f_j||^2) of unit features, optionally dual
normalised (divided by its row sum and by its column sum, the two factors multiplied), which
favours pairs that are distinctive in both directions. The top-k pairs of the whole matrix are
returned.
"""

from __future__ import annotations

import numpy as np

# Guards the L2 normalisation of an all-zero feature row (a padded superpoint).
FEATURE_NORM_EPS = 1e-12


def _unit_rows(features: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(features, axis=1, keepdims=True)
    return features / np.maximum(norms, FEATURE_NORM_EPS)


def superpoint_correspondences(
    src_feats: np.ndarray,
    tgt_feats: np.ndarray,
    num_correspondences: int = 256,
    dual_normalization: bool = True,
    src_masks: np.ndarray | None = None,
    tgt_masks: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Top-k superpoint pairs by (dual-normalised) Gaussian feature correlation.

    src_feats: (M, d) float, tgt_feats: (N, d) float; rows are L2-normalised here (a no-op for
    the model's unit features). src_masks: (M,) bool, tgt_masks: (N,) bool, False = exclude (e.g.
    superpoints that own no points); None = all valid. Normalisation sums run over valid entries
    only. k = min(num_correspondences, valid M * valid N).
    Returns (src_idx (k,) int64 into src_feats, tgt_idx (k,) int64 into tgt_feats,
    scores (k,) float32), sorted by decreasing score.
    """
    src_feats = np.asarray(src_feats, dtype=np.float32)
    tgt_feats = np.asarray(tgt_feats, dtype=np.float32)
    src_valid = np.flatnonzero(np.ones(len(src_feats), bool) if src_masks is None else src_masks)
    tgt_valid = np.flatnonzero(np.ones(len(tgt_feats), bool) if tgt_masks is None else tgt_masks)

    num_pairs = src_valid.size * tgt_valid.size
    k = min(int(num_correspondences), num_pairs)
    if k <= 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty.copy(), np.zeros(0, dtype=np.float32)

    similarity = _unit_rows(src_feats[src_valid]) @ _unit_rows(tgt_feats[tgt_valid]).T
    # ||a - b||^2 = 2 - 2 a.b for unit vectors; clip the rounding that pushes a.b above 1.
    scores = np.exp(2.0 * np.minimum(similarity, 1.0) - 2.0)
    if dual_normalization:
        scores = (scores / scores.sum(axis=1, keepdims=True)) * (
            scores / scores.sum(axis=0, keepdims=True)
        )

    flat = scores.ravel()
    top = np.argpartition(-flat, k - 1)[:k] if k < flat.size else np.arange(flat.size)
    # Deterministic order: score descending, then flat index ascending.
    top = top[np.lexsort((top, -flat[top]))]
    rows, cols = np.divmod(top, scores.shape[1])
    return (
        src_valid[rows].astype(np.int64),
        tgt_valid[cols].astype(np.int64),
        flat[top].astype(np.float32),
    )
