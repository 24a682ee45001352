"""Registration metrics as defined in the UGP paper's appendix (following GeoTransformer).

- RRE: geodesic rotation error, arccos((trace(R_est^T R_gt) - 1) / 2), in degrees.
- RTE: ||t_est - t_gt||_2, in metres.
- RR: share of pairs with RRE < 5 deg and RTE < 2 m (strict, outdoor protocol).
- RRE / RTE are averaged over the registered pairs only; RRE* / RTE* over all pairs.
- mRR: mean RR over the distance splits (10/20/30/40 m).
- PIR (tau = 0.6 m): share of superpoint matches whose two patches contain at least one point
  pair closer than tau after the ground-truth transform.
- IR (tau_1 = 1.0 m): share of point correspondences closer than tau_1 after the ground truth.
Shares (RR, mRR, PIR, IR) are fractions in [0, 1]; multiply by 100 for the paper's percentages.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ugp_core.geometry.se3 import rotation_angle_deg

MAX_RRE_DEG = 5.0
MAX_RTE_M = 2.0
PIR_THRESHOLD_M = 0.6
IR_THRESHOLD_M = 1.0
# Patch-pair distance blocks are computed this many patch pairs at a time (bounds memory).
PIR_PATCH_BLOCK = 64


def relative_rotation_error(r_est: np.ndarray, r_gt: np.ndarray) -> float | np.ndarray:
    """Geodesic angle between rotations, degrees.

    r_est, r_gt: (..., 3, 3) rotation matrices (a (..., 4, 4) transform's block works too via
    T[..., :3, :3]). Returns a float for single matrices, else (...,) float64.
    """
    r_est = np.asarray(r_est, dtype=np.float64)
    return rotation_angle_deg(np.swapaxes(r_est, -1, -2) @ np.asarray(r_gt, dtype=np.float64))


def relative_translation_error(t_est: np.ndarray, t_gt: np.ndarray) -> float | np.ndarray:
    """Euclidean distance between translations, metres. t_est, t_gt: (..., 3)."""
    error = np.linalg.norm(np.asarray(t_est, np.float64) - np.asarray(t_gt, np.float64), axis=-1)
    return float(error) if error.ndim == 0 else error


def registration_errors(
    transform_est: np.ndarray, transform_gt: np.ndarray
) -> tuple[float | np.ndarray, float | np.ndarray]:
    """(RRE deg, RTE m) of (..., 4, 4) transforms; floats for single transforms."""
    transform_est = np.asarray(transform_est, np.float64)
    transform_gt = np.asarray(transform_gt, np.float64)
    return (
        relative_rotation_error(transform_est[..., :3, :3], transform_gt[..., :3, :3]),
        relative_translation_error(transform_est[..., :3, 3], transform_gt[..., :3, 3]),
    )


def is_registered(rre, rte, max_rre: float = MAX_RRE_DEG, max_rte: float = MAX_RTE_M):
    """RRE < max_rre and RTE < max_rte. rre, rte: scalars or (P,) arrays -> bool or (P,) bool."""
    registered = (np.asarray(rre) < max_rre) & (np.asarray(rte) < max_rte)
    return bool(registered) if registered.ndim == 0 else registered


def summarize_registrations(
    rre: ArrayLike, rte: ArrayLike, max_rre: float = MAX_RRE_DEG, max_rte: float = MAX_RTE_M
) -> dict[str, float | int]:
    """Aggregate per-pair errors of one test split.

    rre: (P,) degrees, rte: (P,) metres. Returns {"RR": fraction registered, "RRE", "RTE": means
    over registered pairs (NaN when none, the paper's "--"), "RRE*", "RTE*": means over all pairs,
    "num_pairs", "num_registered"}.
    """
    rre_deg = np.asarray(rre, dtype=np.float64).reshape(-1)
    rte_m = np.asarray(rte, dtype=np.float64).reshape(-1)
    if rre_deg.shape != rte_m.shape or rre_deg.size == 0:
        raise ValueError(
            f"need equally many (> 0) RRE and RTE values, got {rre_deg.size} and {rte_m.size}"
        )
    registered = is_registered(rre_deg, rte_m, max_rre, max_rte)
    num_registered = int(np.count_nonzero(registered))
    return {
        "RR": num_registered / rre_deg.size,
        "RRE": float(rre_deg[registered].mean()) if num_registered else float("nan"),
        "RTE": float(rte_m[registered].mean()) if num_registered else float("nan"),
        "RRE*": float(rre_deg.mean()),
        "RTE*": float(rte_m.mean()),
        "num_pairs": int(rre_deg.size),
        "num_registered": num_registered,
    }


def mean_registration_recall(recall_by_distance: Mapping[Any, float]) -> float:
    """mRR: unweighted mean of the per-distance-split RR values ({10: RR, 20: RR, ...}; the keys,
    distances or their labels, are not read)."""
    if not recall_by_distance:
        raise ValueError("mean_registration_recall needs at least one distance split")
    return float(np.mean(list(recall_by_distance.values())))


def _apply(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ transform[:3, :3].T + transform[:3, 3]


def patch_inlier_ratio(
    src_knn_points: np.ndarray,
    tgt_knn_points: np.ndarray,
    src_knn_masks: np.ndarray,
    tgt_knn_masks: np.ndarray,
    transform_gt: np.ndarray,
    threshold: float = PIR_THRESHOLD_M,
) -> float:
    """PIR of B superpoint matches, given the points of each matched patch pair.

    src_knn_points: (B, K, 3) source-patch points, tgt_knn_points: (B, L, 3) target-patch points
    (as gathered for point matching), src_knn_masks: (B, K) bool, tgt_knn_masks: (B, L) bool
    (False = padding); transform_gt: (4, 4) source -> target. A match counts when some valid pair
    satisfies ||T_gt p - q|| < threshold. Returns a fraction in [0, 1]; 0.0 for B == 0.
    """
    src = _apply(np.asarray(transform_gt, np.float64), np.asarray(src_knn_points, np.float64))
    tgt = np.asarray(tgt_knn_points, np.float64)
    src_masks = np.asarray(src_knn_masks, dtype=bool)
    tgt_masks = np.asarray(tgt_knn_masks, dtype=bool)
    num_matches = src.shape[0]
    if num_matches == 0:
        return 0.0
    threshold_sq = float(threshold) ** 2
    hits = 0
    for start in range(0, num_matches, PIR_PATCH_BLOCK):
        stop = start + PIR_PATCH_BLOCK
        dist_sq = np.square(src[start:stop, :, None, :] - tgt[start:stop, None, :, :]).sum(-1)
        valid = src_masks[start:stop, :, None] & tgt_masks[start:stop, None, :]
        hits += int(np.count_nonzero(((dist_sq < threshold_sq) & valid).any(axis=(1, 2))))
    return hits / num_matches


def inlier_ratio(
    src_corr: np.ndarray,
    tgt_corr: np.ndarray,
    transform_gt: np.ndarray,
    threshold: float = IR_THRESHOLD_M,
) -> float:
    """IR: share of correspondences with ||T_gt src_i - tgt_i|| < threshold.

    src_corr, tgt_corr: (C, 3); transform_gt: (4, 4). Returns a fraction; 0.0 for C == 0.
    """
    src = np.asarray(src_corr, np.float64)
    if src.shape[0] == 0:
        return 0.0
    aligned = _apply(np.asarray(transform_gt, np.float64), src)
    residuals = np.linalg.norm(aligned - np.asarray(tgt_corr, np.float64), axis=1)
    return float(np.mean(residuals < threshold))
