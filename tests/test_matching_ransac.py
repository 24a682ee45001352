"""RANSAC on correspondences: recovery at 90 % outliers, determinism, degenerate input."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from ugp_core.matching import ransac, ransac_registration

SCENE_LOW = np.array([-50.0, -50.0, -2.0])
SCENE_HIGH = np.array([50.0, 50.0, 8.0])
CLUSTER_RADIUS = 3.0


def lidar_like_transform(rng, yaw, max_tilt_deg=5.0, max_translation=50.0):
    tilt = rng.uniform(-max_tilt_deg, max_tilt_deg, 2)
    transform = np.eye(4)
    transform[:3, :3] = Rotation.from_euler("zyx", [np.degrees(yaw), *tilt], degrees=True).as_matrix()
    direction = rng.normal(size=3)
    transform[:3, 3] = direction / np.linalg.norm(direction) * rng.uniform(0.0, max_translation)
    return transform


def apply(transform, points):
    return points @ transform[:3, :3].T + transform[:3, 3]


def rotation_error_deg(a, b):
    cos = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def clustered_correspondences(rng, transform, num_corr=3000, outlier_ratio=0.9, num_clusters=10, noise=0.015):
    """Inliers in a few local clusters (as matched patches give them), noisy by `noise` per axis;
    outliers pair a random source point with a random target point of the scene. Shuffled.
    Returns (src (C,3) float32, tgt (C,3) float32, inlier mask (C,) bool)."""
    num_inliers = round((1.0 - outlier_ratio) * num_corr)
    centers = rng.uniform(SCENE_LOW, SCENE_HIGH, (num_clusters, 3))
    inlier_src = centers[rng.integers(0, num_clusters, num_inliers)]
    inlier_src = inlier_src + rng.uniform(-CLUSTER_RADIUS, CLUSTER_RADIUS, (num_inliers, 3))
    inlier_tgt = apply(transform, inlier_src) + rng.normal(scale=noise, size=(num_inliers, 3))
    outlier_src = rng.uniform(SCENE_LOW, SCENE_HIGH, (num_corr - num_inliers, 3))
    outlier_tgt = apply(transform, rng.uniform(SCENE_LOW, SCENE_HIGH, (num_corr - num_inliers, 3)))
    order = rng.permutation(num_corr)
    src = np.concatenate([inlier_src, outlier_src])[order]
    tgt = np.concatenate([inlier_tgt, outlier_tgt])[order]
    return src.astype(np.float32), tgt.astype(np.float32), (np.arange(num_corr) < num_inliers)[order]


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
    clean_src, clean_tgt, _ = clustered_correspondences(rng, transform, num_corr=500, outlier_ratio=0.0)
    # All inliers: the first batch already proves that ~0 further draws are needed.
    assert count_draws(lambda: ransac_registration(clean_src, clean_tgt, batch_size=256)) == [256]
    # Pure outliers never lower the requirement: drawing stops exactly at the cap.
    noise_src = rng.uniform(SCENE_LOW, SCENE_HIGH, (500, 3))
    noise_tgt = rng.uniform(SCENE_LOW, SCENE_HIGH, (500, 3))
    drawn = count_draws(lambda: ransac_registration(noise_src, noise_tgt, max_iterations=3000, batch_size=1024))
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
