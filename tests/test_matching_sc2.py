"""SC^2 estimator: recovery at 90-95 % outliers, the score cap, determinism, degenerate input."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers.matching_scenes import (
    clustered_correspondences,
    lidar_like_transform,
    rotation_error_deg,
)
from ugp_core.matching import sc2_registration
from ugp_core.matching.spatial_compatibility import compatibility


@settings(derandomize=True, max_examples=15, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    yaw=st.floats(-np.pi, np.pi),
    outliers=st.sampled_from([0.9, 0.95]),
)
def test_recovers_transform_among_90_to_95_percent_outliers(seed, yaw, outliers):
    rng = np.random.default_rng(seed)
    transform = lidar_like_transform(rng, yaw)
    src, tgt, true_inliers = clustered_correspondences(
        rng, transform, num_corr=1500, outlier_ratio=outliers
    )
    estimate, inlier_mask = sc2_registration(src, tgt)
    assert rotation_error_deg(estimate, transform) < 0.1
    assert np.linalg.norm(estimate[:3, 3] - transform[:3, 3]) < 0.05
    assert inlier_mask[true_inliers].all() and inlier_mask.sum() < 1.1 * true_inliers.sum()


def test_only_the_best_scored_enter_the_matrices_when_there_are_too_many():
    rng = np.random.default_rng(3)
    transform = lidar_like_transform(rng, 1.0)
    src, tgt, true_inliers = clustered_correspondences(
        rng, transform, num_corr=3000, outlier_ratio=0.9
    )
    scores = np.where(true_inliers, 0.9, 0.1) + rng.uniform(0, 0.05, len(src))
    # 300 kept by score are all inliers: the estimate is exact, and every inlier is found again.
    estimate, inlier_mask = sc2_registration(
        src, tgt, scores, max_correspondences=300, num_candidates=100
    )
    assert rotation_error_deg(estimate, transform) < 0.1 and inlier_mask[true_inliers].all()
    # Kept by worst score, only outliers enter: no consensus of them explains the inliers.
    wrong, wrong_mask = sc2_registration(
        src, tgt, -scores, max_correspondences=300, num_candidates=100
    )
    assert (
        rotation_error_deg(wrong, transform) > 1.0 and wrong_mask.sum() < 0.2 * true_inliers.sum()
    )


def test_compatibility_is_symmetric_binary_with_an_empty_diagonal():
    rng = np.random.default_rng(0)
    src = rng.uniform(-20, 20, (50, 3))
    tgt = src + rng.normal(0, 0.5, src.shape)
    matrix = compatibility(src, tgt, 1.2)
    assert matrix.dtype == np.float32 and set(np.unique(matrix)) <= {0.0, 1.0}
    np.testing.assert_array_equal(matrix, matrix.T)
    assert not matrix.diagonal().any()
    i, j = np.argwhere(matrix == 1)[0]
    assert abs(np.linalg.norm(src[i] - src[j]) - np.linalg.norm(tgt[i] - tgt[j])) < 1.2


def test_deterministic_and_degenerate_input():
    rng = np.random.default_rng(5)
    transform = lidar_like_transform(rng, -2.0)
    src, tgt, _ = clustered_correspondences(rng, transform, num_corr=800, outlier_ratio=0.8)
    first, second = sc2_registration(src, tgt), sc2_registration(src, tgt)
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])
    estimate, mask = sc2_registration(src[:2], tgt[:2])
    np.testing.assert_array_equal(estimate, np.eye(4))
    assert mask.shape == (2,) and not mask.any()
