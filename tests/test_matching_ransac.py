"""RANSAC on correspondences: recovery at 90 % outliers, determinism, degenerate input."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers.matching_scenes import (
    SCENE_HIGH,
    SCENE_LOW,
    clustered_correspondences,
    lidar_like_transform,
    rotation_error_deg,
)
from ugp_core.matching import ransac, ransac_registration
from ugp_core.matching.inliers import squared_residuals
from ugp_core.matching.kabsch import weighted_kabsch


@settings(derandomize=True, max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), yaw=st.floats(-np.pi, np.pi))
def test_recovers_transform_at_90_percent_outliers(seed, yaw):
    rng = np.random.default_rng(seed)
    transform = lidar_like_transform(rng, yaw)
    src, tgt, true_inliers = clustered_correspondences(rng, transform)
    estimate, inlier_mask = ransac_registration(src, tgt, seed=seed)
    assert estimate.shape == (4, 4) and estimate.dtype == np.float64
    assert rotation_error_deg(estimate, transform) < 0.1
    assert np.linalg.norm(estimate[:3, 3] - transform[:3, 3]) < 0.05
    assert inlier_mask[true_inliers].all()
    assert inlier_mask.sum() < 1.05 * true_inliers.sum()


def test_seeded_and_deterministic():
    rng = np.random.default_rng(11)
    transform = lidar_like_transform(rng, 0.5)
    src, tgt, _ = clustered_correspondences(rng, transform, num_corr=1000, outlier_ratio=0.8)
    first = ransac_registration(src, tgt, seed=4)
    second = ransac_registration(src, tgt, seed=4)
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])


def count_draws(fn):
    """Run fn() while recording the batch sizes RANSAC draws."""
    drawn = []
    original = ransac._draw_distinct_triples

    def recording(rng, num_points, count):
        drawn.append(count)
        return original(rng, num_points, count)

    ransac._draw_distinct_triples = recording
    try:
        fn()
    finally:
        ransac._draw_distinct_triples = original
    return drawn


def test_adaptive_stopping_and_iteration_cap():
    rng = np.random.default_rng(2)
    transform = lidar_like_transform(rng, 1.0)
    clean_src, clean_tgt, _ = clustered_correspondences(
        rng, transform, num_corr=500, outlier_ratio=0.0
    )
    # All inliers: the first batch already proves that ~0 further draws are needed.
    assert count_draws(lambda: ransac_registration(clean_src, clean_tgt, batch_size=256)) == [256]
    # Pure outliers never lower the requirement: drawing stops exactly at the cap.
    noise_src = rng.uniform(SCENE_LOW, SCENE_HIGH, (500, 3))
    noise_tgt = rng.uniform(SCENE_LOW, SCENE_HIGH, (500, 3))
    drawn = count_draws(
        lambda: ransac_registration(noise_src, noise_tgt, max_iterations=3000, batch_size=1024)
    )
    assert drawn == [1024, 1024, 952]


def test_minimal_samples_are_distinct_triples():
    samples = ransac._draw_distinct_triples(np.random.default_rng(0), 4, 20000)
    assert samples.min() >= 0 and samples.max() <= 3
    assert np.all(samples[:, 0] != samples[:, 1]) and np.all(samples[:, 1] != samples[:, 2])
    assert np.all(samples[:, 0] != samples[:, 2])
    # Uniform over the 24 ordered triples of 4 points.
    counts = np.unique(samples @ np.array([16, 4, 1]), return_counts=True)[1]
    assert counts.size == 24 and counts.min() > 0.8 * 20000 / 24


def test_fewer_than_three_correspondences():
    transform, inliers = ransac_registration(np.zeros((2, 3)), np.ones((2, 3)))
    np.testing.assert_array_equal(transform, np.eye(4))
    assert inliers.shape == (2,) and not inliers.any()


@settings(derandomize=True, max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_result_is_a_refit_fixed_point(seed):
    """The returned inliers are exactly those of the returned transform, and refitting on them
    gives that transform back: the refits ran until the inlier set stopped changing."""
    rng = np.random.default_rng(seed)
    transform = lidar_like_transform(rng, rng.uniform(-np.pi, np.pi))
    # Wide inlier noise: many correspondences sit near the 0.6 m bound, where a fixed small
    # number of refits leaves the inlier set still moving.
    src, tgt, _ = clustered_correspondences(rng, transform, num_corr=800, outlier_ratio=0.6)
    tgt = tgt + rng.normal(0, 0.25, tgt.shape)
    estimate, inliers = ransac_registration(src, tgt, seed=seed)
    np.testing.assert_array_equal(inliers, squared_residuals(estimate, src, tgt) < 0.6**2)
    np.testing.assert_allclose(weighted_kabsch(src[inliers], tgt[inliers]), estimate, atol=1e-9)
