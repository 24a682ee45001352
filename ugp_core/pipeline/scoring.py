"""Scoring: a refined alignment of a pair's matches becomes a Registration with a calibrated
confidence (ugp_core.pipeline.confidence), the same way for every fallback candidate and for the
corridor search's re-located answer."""

from __future__ import annotations

import numpy as np

from ugp_core.pipeline.coarse_to_fine import PairMatches, inlier_mask
from ugp_core.pipeline.confidence import (
    ConfidenceModel,
    confidence_features,
    superpoint_consistency,
)
from ugp_core.pipeline.encoding import Encoding
from ugp_core.pipeline.fallback import ChainStep
from ugp_core.pipeline.refine import Refinement
from ugp_core.pipeline.registration import Registration


def score_alignment(
    source: Encoding,
    target: Encoding,
    matches: PairMatches,
    step: ChainStep,
    refinement: Refinement,
    confidence_model: ConfidenceModel,
    *,
    acceptance_radius: float,
    coarse_voxel: float,
    return_correspondences: bool,
    timings: dict[str, float],
    inliers: np.ndarray | None = None,
) -> tuple[Registration, np.ndarray]:
    """The registration of `refinement`'s transform and its (6,) confidence features.

    inliers: (C,) bool over matches.correspondences, the global estimate's; counted here at the
    transform when None (a re-located answer, whose global estimate's inliers are not its own).
    timings is the dict the Registration reports (filled by the caller)."""
    correspondences = matches.correspondences
    transform = np.asarray(refinement.transform, dtype=np.float64)
    if inliers is None:
        inliers = inlier_mask(correspondences, transform, acceptance_radius)
    consistency = superpoint_consistency(
        source.superpoints[matches.src_nodes],
        target.superpoints[matches.tgt_nodes],
        transform,
        coarse_voxel,
    )
    features = confidence_features(
        int(inliers.sum()),
        len(correspondences),
        consistency,
        refinement.fitness,
        refinement.translation_conditioning,
        refinement.alignment_sharpness,
    )
    confidence = confidence_model.confidence(features, refinement.facing_sharpness)
    pairs = superpoint_matches = None
    if return_correspondences:
        pairs = np.hstack([correspondences.src_points, correspondences.tgt_points]).astype(
            np.float32
        )
        superpoint_matches = np.stack([matches.src_nodes, matches.tgt_nodes], axis=1).astype(
            np.int64
        )
    registration = Registration(
        transform=transform,
        ok=confidence >= confidence_model.threshold,
        confidence=confidence,
        inliers=int(inliers.sum()),
        num_correspondences=len(correspondences),
        timings_ms=timings,
        estimator=step.estimator,
        hypothesis=step.hypothesis,
        refined=refinement.applied,
        fitness=refinement.fitness,
        translation_conditioning=refinement.translation_conditioning,
        alignment_sharpness=refinement.alignment_sharpness,
        facing_sharpness=refinement.facing_sharpness,
        corridor_shift=refinement.corridor_shift,
        correspondences=pairs,
        superpoint_matches=superpoint_matches,
    )
    return registration, features
