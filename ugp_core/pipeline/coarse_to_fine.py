"""Matching two encodings (numpy): coarse superpoint matches -> per-patch optimal transport ->
point correspondences, then the rigid estimate (LGR or RANSAC).

Same steps and parameters as ugp_core.model.register (the torch reference path):
    superpoint_correspondences (Gaussian correlation, dual normalisation, top-k)
    patch scores f_i . f_j / sqrt(df) on the fine features of each matched patch pair
        (pairs of similar patch size batched together, each group cut to its largest patch)
    log_optimal_transport with the model's learned dustbin (each patch pair stopped at
        matching.sinkhorn_tolerance), exp, dustbin row/column dropped
    select_point_pairs, as extract_point_correspondences (mutual top-k above the confidence
        threshold)
    local_to_global_registration, or ransac_registration on the same correspondences
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ugp_core.config import ESTIMATORS, MatchingConfig
from ugp_core.matching import (
    Correspondences,
    local_to_global_registration,
    log_optimal_transport,
    ransac_registration,
    sc2_registration,
    superpoint_correspondences,
)
from ugp_core.matching.inliers import squared_residuals
from ugp_core.matching.point_matching import select_point_pairs
from ugp_core.pipeline.encoding import Encoding

RANSAC_SEED = 0  # fixed: the same request always gets the same answer
# Patches hold up to K points, but a LiDAR scan's are mostly sparse (bench pair: median 14-16
# real points of 64), so one (P, K, K) batch is ~90 % padding. Pairs are matched in groups of
# similar patch size, each cut to its largest patch: the ladder of group widths grows by
# BUCKET_GROWTH from MIN_BUCKET_WIDTH (smaller patches share the first group).
BUCKET_GROWTH = 1.5
MIN_BUCKET_WIDTH = 8


@dataclass(frozen=True)
class PairMatches:
    correspondences: Correspondences  # C point pairs, patch_index into the superpoint matches
    src_nodes: np.ndarray  # (P,) int64 superpoint indices of the source encoding
    tgt_nodes: np.ndarray  # (P,) int64 superpoint indices of the target encoding


def _width_buckets(rows: np.ndarray, cols: np.ndarray) -> list[np.ndarray]:
    """Pair indices grouped by patch size: rows, cols (P,) int64, the real points of each pair's
    source / target patch. A group holds the pairs whose larger patch falls on one step of the
    BUCKET_GROWTH ladder above MIN_BUCKET_WIDTH, in increasing pair order."""
    width = np.maximum(np.maximum(rows, cols), 1)
    steps = np.ceil(np.log(np.maximum(width / MIN_BUCKET_WIDTH, 1.0)) / math.log(BUCKET_GROWTH))
    steps = steps.astype(np.int64)
    return [np.flatnonzero(steps == step) for step in np.unique(steps)]


def match_encodings(
    src: Encoding, tgt: Encoding, matching: MatchingConfig, dustbin: float
) -> PairMatches:
    """Point correspondences between two encodings of the same model (dustbin: its learned
    Sinkhorn dustbin score)."""
    src_nodes, tgt_nodes, _ = superpoint_correspondences(
        src.superpoint_features,
        tgt.superpoint_features,
        matching.num_superpoint_correspondences,
        matching.dual_normalization,
        src_masks=src.node_masks,
        tgt_masks=tgt.node_masks,
    )
    rows = src.knn_masks[src_nodes].sum(axis=1)
    cols = tgt.knn_masks[tgt_nodes].sum(axis=1)
    scale = math.sqrt(src.fine_features.shape[1])
    # Empty columns when there are no superpoint pairs, so the concatenation below is defined.
    found = [
        (np.zeros(0, np.int64),) * 3
        + (np.zeros(0, np.float32), np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32))
    ]
    for items in _width_buckets(rows, cols):
        src_points, src_features, src_masks = src.patches(src_nodes[items], int(rows[items].max()))
        tgt_points, tgt_features, tgt_masks = tgt.patches(tgt_nodes[items], int(cols[items].max()))
        scores = src_features @ tgt_features.transpose(0, 2, 1) / scale
        log_assignment = log_optimal_transport(
            scores,
            dustbin,
            matching.sinkhorn_iterations,
            src_masks,
            tgt_masks,
            tolerance=matching.sinkhorn_tolerance,
        )
        patch, src_idx, tgt_idx, pair_scores = select_point_pairs(
            np.exp(log_assignment[:, :-1, :-1]),
            src_masks,
            tgt_masks,
            k=matching.topk,
            threshold=matching.confidence_threshold,
            mutual=matching.mutual,
        )
        found.append(
            (
                items[patch],
                src_idx,
                tgt_idx,
                pair_scores,
                src_points[patch, src_idx],
                tgt_points[patch, tgt_idx],
            )
        )
    patch_index, src_idx, tgt_idx, pair_scores, src_points, tgt_points = (
        np.concatenate(column) for column in zip(*found, strict=True)
    )
    # The order of one batch over all pairs, which RANSAC's seeded draws index into.
    order = np.lexsort((tgt_idx, src_idx, patch_index))
    correspondences = Correspondences(
        src_points[order], tgt_points[order], pair_scores[order], patch_index[order]
    )
    return PairMatches(correspondences, src_nodes, tgt_nodes)


def subset(correspondences: Correspondences, keep: np.ndarray) -> Correspondences:
    """The correspondences where keep (C,) bool is True."""
    return Correspondences(
        correspondences.src_points[keep],
        correspondences.tgt_points[keep],
        correspondences.scores[keep],
        correspondences.patch_index[keep],
    )


def inlier_mask(
    correspondences: Correspondences, transform: np.ndarray, radius: float
) -> np.ndarray:
    """(C,) bool: ||T src_i - tgt_i|| < radius."""
    return squared_residuals(transform, correspondences.src_points, correspondences.tgt_points) < (
        radius * radius
    )


def estimate_transform(
    correspondences: Correspondences, estimator: str, matching: MatchingConfig
) -> tuple[np.ndarray, int]:
    """(transform (4, 4) float64 with tgt ~= T @ src, inlier count at
    matching.acceptance_radius)."""
    if estimator == "lgr":
        result = local_to_global_registration(
            correspondences,
            matching.acceptance_radius,
            matching.min_patch_correspondences,
            matching.lgr_refinement_steps,
        )
        return result.transform, result.num_inliers
    if estimator == "ransac":
        transform, inlier_mask = ransac_registration(
            correspondences.src_points,
            correspondences.tgt_points,
            inlier_threshold=matching.acceptance_radius,
            seed=RANSAC_SEED,
        )
        return transform, int(np.count_nonzero(inlier_mask))
    if estimator == "sc2":
        transform, inlier_mask = sc2_registration(
            correspondences.src_points,
            correspondences.tgt_points,
            correspondences.scores,
            inlier_threshold=matching.acceptance_radius,
            compatibility_threshold=2.0 * matching.acceptance_radius,
        )
        return transform, int(np.count_nonzero(inlier_mask))
    raise ValueError(f"unknown estimator {estimator!r}; allowed: {', '.join(ESTIMATORS)}")
