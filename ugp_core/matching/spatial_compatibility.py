"""Second-order spatial compatibility (SC^2-PCR, Chen et al., CVPR 2022): a global estimator that
finds the consistent set among many outliers without random sampling.

Two correspondences are compatible when a rigid motion can keep both: their source and target
points are equally far apart (within `compatibility_threshold`). An outlier is compatible with
an inlier by chance; two correspondences that share many compatible neighbours rarely are, so
the second-order measure SC2[i, j] = C[i, j] * sum_k C[i, k] C[k, j] separates inliers from
outliers far better than C. Seeds are the correspondences of highest SC^2 degree; each seed's
consensus set is its `consensus_size` most SC^2-compatible partners, fitted by Kabsch; the
hypothesis with the most inliers over all correspondences wins, and is refitted on its inliers.
Deterministic, and bounded: at most `max_correspondences` (the best-scored) enter the (N, N)
matrices, so memory is O(N^2) and time O(N^2 * candidates).
"""

from __future__ import annotations

import numpy as np

from ugp_core.matching.inliers import count_inliers
from ugp_core.matching.kabsch import refit_on_inliers, weighted_kabsch

MIN_CORRESPONDENCES = 3


def _pairwise_distances(points: np.ndarray) -> np.ndarray:
    """(N, N) float32 Euclidean distances of (N, 3) points."""
    points = points.astype(np.float32)
    squared = np.square(points).sum(axis=1)
    gram = points @ points.T
    return np.sqrt(np.maximum(squared[:, None] + squared[None, :] - 2.0 * gram, 0.0))


def compatibility(src: np.ndarray, tgt: np.ndarray, threshold: float) -> np.ndarray:
    """(N, N) float32 first-order compatibility: 1 where | |s_i - s_j| - |q_i - q_j| | < threshold,
    0 elsewhere and on the diagonal. src, tgt: (N, 3)."""
    consistent = np.abs(_pairwise_distances(src) - _pairwise_distances(tgt)) < threshold
    np.fill_diagonal(consistent, False)
    return consistent.astype(np.float32)


def sc2_registration(
    src: np.ndarray,
    tgt: np.ndarray,
    scores: np.ndarray | None = None,
    inlier_threshold: float = 0.6,
    compatibility_threshold: float = 1.2,
    max_correspondences: int = 2000,
    num_candidates: int = 400,
    num_seeds: int = 100,
    consensus_size: int = 30,
    max_refits: int = 20,
) -> tuple[np.ndarray, np.ndarray]:
    """Rigid transform from correspondences src[i] <-> tgt[i] by SC^2 seeding and consensus.

    src, tgt: (C, 3) float; scores: (C,) matching scores that choose which max_correspondences
    enter the compatibility matrices when C is larger (None: the first ones). inlier_threshold:
    residual bound (m) for scoring and the final refit; compatibility_threshold: allowed change
    of a pairwise distance (m), 2 x inlier_threshold as in SC^2-PCR on KITTI. num_candidates:
    correspondences of highest first-order degree whose SC^2 rows are computed; num_seeds: the
    ones of highest SC^2 degree among them that seed a hypothesis.
    Returns (transform (4, 4) float64 with tgt ~= T @ src, inlier_mask (C,) bool). With fewer
    than 3 correspondences: (identity, all False).
    """
    src = np.asarray(src, dtype=np.float64)
    tgt = np.asarray(tgt, dtype=np.float64)
    num_corr = src.shape[0]
    if num_corr < MIN_CORRESPONDENCES:
        return np.eye(4), np.zeros(num_corr, dtype=bool)
    kept = np.arange(num_corr)
    if num_corr > max_correspondences:
        order = (
            np.arange(num_corr)
            if scores is None
            else np.argsort(-np.asarray(scores), kind="stable")
        )
        kept = np.sort(order[:max_correspondences])
    first_order = compatibility(src[kept], tgt[kept], compatibility_threshold)

    degree = first_order.sum(axis=1)
    candidates = np.argsort(-degree, kind="stable")[:num_candidates]
    # Rows of SC2 = C * (C @ C) for the candidates only: O(candidates x N^2), not O(N^3).
    second_order = first_order[candidates] * (first_order[candidates] @ first_order)
    seeds = np.argsort(-second_order.sum(axis=1), kind="stable")[:num_seeds]
    size = min(consensus_size, len(kept) - 1)
    partners = np.argsort(-second_order[seeds], axis=1, kind="stable")[:, :size]
    members = np.concatenate([candidates[seeds][:, None], partners], axis=1)  # (S, size + 1)
    hypotheses = weighted_kabsch(src[kept][members], tgt[kept][members])
    counts = count_inliers(hypotheses, src, tgt, inlier_threshold)
    return refit_on_inliers(
        hypotheses[int(np.argmax(counts))], src, tgt, inlier_threshold, max_refits
    )
