"""Weighted least-squares rigid alignment (Kabsch / weighted Procrustes), batched.

Two entry points share one closed-form solver:
- `weighted_kabsch` for dense batches (B, n, 3) or a single set (n, 3);
- `segment_weighted_kabsch` for a flat list of correspondences split into segments (one
  transform per segment, e.g. per patch), which avoids padding ragged patches into a batch.

All arithmetic is float64: the results feed inlier tests at the centimetre level on scenes with
coordinates of tens of metres, where float32 rounding is already visible.
"""

from __future__ import annotations

import numpy as np

from ugp_core.matching.inliers import squared_residuals

# A weight total at or below this counts as "no correspondences": the solver returns identity
# instead of an arbitrary rotation from the SVD of a zero matrix.
WEIGHT_SUM_EPS = 1e-12


def _transforms_from_covariance(
    covariance: np.ndarray, src_centroid: np.ndarray, tgt_centroid: np.ndarray, valid: np.ndarray
) -> np.ndarray:
    """Closed-form rotation + translation from cross-covariances.

    covariance: (B, 3, 3) float64, sum_i w_i (s_i - cs)(t_i - ct)^T; src_centroid, tgt_centroid:
    (B, 3) float64; valid: (B,) bool (False -> identity). Returns (B, 4, 4) float64.
    """
    u, _, vt = np.linalg.svd(covariance)
    v = np.swapaxes(vt, -1, -2)
    ut = np.swapaxes(u, -1, -2)
    # Reflection fix: flip the axis of the smallest singular value when V U^T is improper.
    # `det < 0`, not sign(det): a rank-deficient covariance (collinear points) has det == 0.
    flip = np.where(np.linalg.det(v @ ut) < 0.0, -1.0, 1.0)
    v[..., :, 2] *= flip[:, None]
    rotation = v @ ut
    translation = tgt_centroid - np.einsum("bij,bj->bi", rotation, src_centroid)

    transforms = np.tile(np.eye(4), (covariance.shape[0], 1, 1))
    transforms[:, :3, :3] = rotation
    transforms[:, :3, 3] = translation
    transforms[~valid] = np.eye(4)
    return transforms


def weighted_kabsch(
    src: np.ndarray, tgt: np.ndarray, weights: np.ndarray | None = None
) -> np.ndarray:
    """Rigid transform T minimising sum_i w_i ||T src_i - tgt_i||^2 (tgt ~= T @ src).

    src, tgt: (B, n, 3) or (n, 3), any float dtype. weights: (B, n) or (n,), non-negative, or None
    for uniform weights; normalised per batch item internally. A batch item whose weights sum to
    zero (or that has n == 0) yields the identity.
    Returns (B, 4, 4) float64, or (4, 4) float64 for unbatched input.
    """
    src = np.asarray(src, dtype=np.float64)
    tgt = np.asarray(tgt, dtype=np.float64)
    if src.shape != tgt.shape or src.shape[-1] != 3 or src.ndim not in (2, 3):
        raise ValueError(
            f"src and tgt must both be (n, 3) or (B, n, 3); got {src.shape} and {tgt.shape}"
        )
    unbatched = src.ndim == 2
    if unbatched:
        src, tgt = src[None], tgt[None]
    if weights is None:
        weights = np.ones(src.shape[:2], dtype=np.float64)
    else:
        weights = np.asarray(weights, dtype=np.float64).reshape(src.shape[:2])

    weight_sum = weights.sum(axis=1)
    valid = weight_sum > WEIGHT_SUM_EPS
    normalized = (weights / np.maximum(weight_sum, WEIGHT_SUM_EPS)[:, None])[
        :, None, :
    ]  # (B, 1, n)
    # Small matmuls (a few x n x 3) rather than einsum: same sums, several times faster.
    src_centroid = np.matmul(normalized, src)  # (B, 1, 3)
    tgt_centroid = np.matmul(normalized, tgt)
    weighted_src = np.swapaxes(src - src_centroid, 1, 2) * normalized  # (B, 3, n)
    covariance = np.matmul(weighted_src, tgt - tgt_centroid)
    src_centroid, tgt_centroid = src_centroid[:, 0], tgt_centroid[:, 0]

    transforms = _transforms_from_covariance(covariance, src_centroid, tgt_centroid, valid)
    return transforms[0] if unbatched else transforms


def segment_weighted_kabsch(
    src: np.ndarray,
    tgt: np.ndarray,
    weights: np.ndarray,
    segment_ids: np.ndarray,
    num_segments: int,
) -> np.ndarray:
    """One weighted Kabsch fit per segment of a flat correspondence list.

    src, tgt: (C, 3) float; weights: (C,) non-negative float; segment_ids: (C,) int64 in
    [0, num_segments). Segments need not be contiguous. Returns (num_segments, 4, 4) float64;
    segments with zero total weight (or no members) get the identity.
    """
    src = np.asarray(src, dtype=np.float64)
    tgt = np.asarray(tgt, dtype=np.float64)
    weights = np.asarray(weights, dtype=np.float64)
    segment_ids = np.asarray(segment_ids, dtype=np.int64)

    weight_sum = np.bincount(segment_ids, weights=weights, minlength=num_segments)
    valid = weight_sum > WEIGHT_SUM_EPS
    normalized = weights / np.maximum(weight_sum, WEIGHT_SUM_EPS)[segment_ids]

    def segment_sum(values: np.ndarray) -> np.ndarray:
        """(C, k) -> (num_segments, k): one bincount over (segment, column) keys."""
        width = values.shape[1]
        keys = segment_ids[:, None] * width + np.arange(width)
        summed = np.bincount(keys.ravel(), weights=values.ravel(), minlength=num_segments * width)
        return summed.reshape(num_segments, width)

    src_centroid = segment_sum(src * normalized[:, None])
    tgt_centroid = segment_sum(tgt * normalized[:, None])
    # Centre before forming outer products so the covariance does not lose the centimetre-level
    # signal to cancellation against the (tens of metres) centroid terms.
    src_centered = (src - src_centroid[segment_ids]) * normalized[:, None]
    tgt_centered = tgt - tgt_centroid[segment_ids]
    outer = src_centered[:, :, None] * tgt_centered[:, None, :]
    covariance = segment_sum(outer.reshape(-1, 9)).reshape(num_segments, 3, 3)

    return _transforms_from_covariance(covariance, src_centroid, tgt_centroid, valid)


def refit_on_inliers(
    transform: np.ndarray,
    src: np.ndarray,
    tgt: np.ndarray,
    inlier_threshold: float,
    max_refits: int = 20,
) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares refits of `transform` (4, 4) on its inliers (residual < inlier_threshold) of
    src[i] <-> tgt[i] (C, 3), until the inlier set stops changing (at most max_refits).

    A fixed point, not a fixed count: two nearly equal correspondence sets (e.g. from encoders
    that differ by float rounding) whose best hypotheses differ then still end at the same
    transform, where a fixed number of refits left them ~1e-2 apart.
    Returns (transform (4, 4) float64, inlier_mask (C,) bool)."""
    threshold_sq = float(inlier_threshold) ** 2
    transform = np.asarray(transform, np.float64)
    inliers = squared_residuals(transform, src, tgt) < threshold_sq
    for _ in range(max_refits):
        if np.count_nonzero(inliers) < 3:
            break
        transform = weighted_kabsch(src[inliers], tgt[inliers])
        refitted = squared_residuals(transform, src, tgt) < threshold_sq
        if np.array_equal(refitted, inliers):
            break
        inliers = refitted
    return transform, inliers
