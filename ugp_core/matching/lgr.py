"""Local-to-global registration (LGR, GeoTransformer) on patch-structured correspondences.

1. Local: every patch pair with >= min_patch_correspondences point pairs proposes one hypothesis,
   a weighted Kabsch fit of its own correspondences (weights = matching scores).
2. Global: every hypothesis is scored by its inliers (residual < acceptance_radius) over ALL
   correspondences; the best one wins.
3. Refinement: num_refinement_steps times, take the inliers under the current transform and refit
   a weighted Kabsch on them alone.
If no patch qualifies, one weighted Kabsch over all correspondences replaces step 1-2 (refinement
still runs), as in GeoTransformer's degenerate branch. Ties between hypotheses go to the first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ugp_core.matching.inliers import count_inliers, squared_residuals
from ugp_core.matching.kabsch import WEIGHT_SUM_EPS, segment_weighted_kabsch, weighted_kabsch
from ugp_core.matching.point_matching import Correspondences


@dataclass(frozen=True, eq=False)
class LGRResult:
    """transform: (4, 4) float64, tgt ~= transform @ src; inlier_mask: (C,) bool, residual <
    acceptance_radius under `transform`; num_inliers: inlier_mask.sum(); num_hypotheses: number
    of patch hypotheses scored (0 when the all-correspondence fallback was used)."""

    transform: np.ndarray
    inlier_mask: np.ndarray
    num_inliers: int
    num_hypotheses: int


def local_to_global_registration(
    correspondences: Correspondences,
    acceptance_radius: float = 0.6,
    min_patch_correspondences: int = 3,
    num_refinement_steps: int = 5,
) -> LGRResult:
    """Estimate the source -> target transform from patch-structured correspondences.

    correspondences: C point pairs (float32 points, (C,) scores as weights, (C,) int64
    patch_index). acceptance_radius: inlier residual bound in metres. Returns LGRResult; with
    C == 0 the transform is the identity and there are no inliers.
    """
    src = np.asarray(correspondences.src_points, dtype=np.float64)
    tgt = np.asarray(correspondences.tgt_points, dtype=np.float64)
    weights = np.asarray(correspondences.scores, dtype=np.float64)
    num_corr = src.shape[0]
    if num_corr == 0:
        return LGRResult(np.eye(4), np.zeros(0, dtype=bool), 0, 0)

    _, patch_ids = np.unique(correspondences.patch_index, return_inverse=True)
    patch_ids = patch_ids.reshape(-1)
    patch_sizes = np.bincount(patch_ids)
    patch_transforms = segment_weighted_kabsch(src, tgt, weights, patch_ids, patch_sizes.shape[0])
    hypotheses = patch_transforms[patch_sizes >= min_patch_correspondences]

    if hypotheses.shape[0] > 0:
        inlier_counts = count_inliers(hypotheses, src, tgt, acceptance_radius)
        transform = hypotheses[int(np.argmax(inlier_counts))]
    else:
        transform = weighted_kabsch(src, tgt, weights)

    radius_sq = float(acceptance_radius) ** 2
    for _ in range(num_refinement_steps):
        inliers = squared_residuals(transform, src, tgt) < radius_sq
        inlier_weights = weights * inliers
        # With no weighted inliers a refit would collapse to the identity; keep the estimate.
        if inlier_weights.sum() <= WEIGHT_SUM_EPS:
            break
        transform = weighted_kabsch(src, tgt, inlier_weights)

    inlier_mask = squared_residuals(transform, src, tgt) < radius_sq
    return LGRResult(
        transform=transform,
        inlier_mask=inlier_mask,
        num_inliers=int(np.count_nonzero(inlier_mask)),
        num_hypotheses=int(hypotheses.shape[0]),
    )
