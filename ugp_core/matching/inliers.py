"""Inlier tests of rigid-transform hypotheses against correspondences.

Scoring H hypotheses on C correspondences is the hot loop of both LGR and RANSAC. The squared
residual ||R s + t - q||^2 expands into a dot product between a 17-vector per hypothesis and a
17-vector per correspondence, so the (H, C) residual matrix is a BLAS matrix product, computed
in blocks of hypotheses (which also bounds memory).
"""

from __future__ import annotations

import numpy as np

# Elements of one (hypotheses x correspondences) residual block. Kept small on purpose: OpenBLAS
# threads a GEMM above ~1e6 multiply-adds (here outputs x 17), and for these tiny-K products the
# threaded path is slower even on an idle box; on a loaded 2-core machine it measured 10-100x
# slower than single-threaded. 2**15 outputs x 17 stays under that size.
RESIDUAL_BLOCK_ELEMENTS = 1 << 15


def squared_residuals(transform: np.ndarray, src: np.ndarray, tgt: np.ndarray) -> np.ndarray:
    """||T src_i - tgt_i||^2 for one transform.

    transform: (4, 4); src, tgt: (C, 3). Returns (C,) float64.
    """
    transform = np.asarray(transform, dtype=np.float64)
    aligned = np.asarray(src, dtype=np.float64) @ transform[:3, :3].T + transform[:3, 3]
    return np.square(aligned - np.asarray(tgt, dtype=np.float64)).sum(axis=1)


def _correspondence_features(src: np.ndarray, tgt: np.ndarray) -> np.ndarray:
    """(17, C) float64 rows: [vec(q s^T) (9), s (3), q (3), |s|^2 + |q|^2, 1]."""
    src_t, tgt_t = src.T, tgt.T
    features = np.empty((17, src.shape[0]))
    np.multiply(tgt_t[:, None, :], src_t[None, :, :], out=features[:9].reshape(3, 3, -1))
    features[9:12] = src_t
    features[12:15] = tgt_t
    features[15] = np.square(src_t).sum(axis=0) + np.square(tgt_t).sum(axis=0)
    features[16] = 1.0
    return features


def _hypothesis_coefficients(transforms: np.ndarray) -> np.ndarray:
    """(H, 17) float64 matching `_correspondence_features`.

    ||R s + t - q||^2 = |s|^2 + |q|^2 + |t|^2 + 2 (R^T t).s - 2 t.q - 2 sum_ab R_ab q_a s_b.
    """
    rotations = transforms[:, :3, :3]
    translations = transforms[:, :3, 3]
    rt_t = np.einsum("hab,ha->hb", rotations, translations)
    ones = np.ones((transforms.shape[0], 1))
    t_norm = np.square(translations).sum(axis=1, keepdims=True)
    return np.concatenate(
        [-2.0 * rotations.reshape(-1, 9), 2.0 * rt_t, -2.0 * translations, ones, t_norm], axis=1
    )


def count_inliers(
    transforms: np.ndarray, src: np.ndarray, tgt: np.ndarray, radius: float
) -> np.ndarray:
    """Number of correspondences with ||T_h src_i - tgt_i|| < radius, for every hypothesis h.

    transforms: (H, 4, 4); src, tgt: (C, 3). Returns (H,) int64.
    """
    transforms = np.asarray(transforms, dtype=np.float64)
    src = np.asarray(src, dtype=np.float64)
    tgt = np.asarray(tgt, dtype=np.float64)
    num_hypotheses, num_corr = transforms.shape[0], src.shape[0]
    if num_hypotheses == 0 or num_corr == 0:
        return np.zeros(num_hypotheses, dtype=np.int64)

    # Centre both sides so the expanded terms stay small (less cancellation): with s' = s - cs and
    # q' = q - cq, the residual is R s' + (R cs + t - cq) - q'.
    src_center = src.mean(axis=0)
    tgt_center = tgt.mean(axis=0)
    centered = transforms.copy()
    centered[:, :3, 3] += transforms[:, :3, :3] @ src_center - tgt_center
    features = _correspondence_features(src - src_center, tgt - tgt_center)
    coefficients = _hypothesis_coefficients(centered)

    radius_sq = float(radius) ** 2
    counts = np.empty(num_hypotheses, dtype=np.int64)
    block = max(1, RESIDUAL_BLOCK_ELEMENTS // num_corr)
    for start in range(0, num_hypotheses, block):
        residuals_sq = coefficients[start : start + block] @ features
        counts[start : start + block] = np.count_nonzero(residuals_sq < radius_sq, axis=1)
    return counts
