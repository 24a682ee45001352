"""Local-to-global registration on synthetic, patch-structured correspondences."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers.matching_scenes import (
    SCENE_HIGH,
    SCENE_LOW,
    apply,
    lidar_like_transform,
    patch_structured_correspondences,
    rotation_error_deg,
)
from ugp_core.matching import Correspondences, local_to_global_registration


@settings(derandomize=True, max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), yaw=st.floats(-np.pi, np.pi))
def test_recovers_transform_at_70_percent_outliers(seed, yaw):
    rng = np.random.default_rng(seed)
    transform = lidar_like_transform(rng, yaw)
    corr, true_inliers = patch_structured_correspondences(rng, transform)
    assert np.isclose(1.0 - true_inliers.mean(), 0.7)

    result = local_to_global_registration(corr)
    assert result.transform.shape == (4, 4) and result.transform.dtype == np.float64
    assert rotation_error_deg(result.transform, transform) < 0.1
    assert np.linalg.norm(result.transform[:3, 3] - transform[:3, 3]) < 0.05
    # The reported inliers are the true ones (plus the odd local mismatch within 0.6 m).
    assert result.inlier_mask[true_inliers].all()
    assert result.num_inliers == int(result.inlier_mask.sum()) < 1.1 * true_inliers.sum()
    assert result.num_hypotheses == int(np.sum(np.bincount(corr.patch_index) >= 3))


def test_patch_order_does_not_matter():
    """patch_index need not be sorted or contiguous: shuffling rows and relabelling patches
    gives the same estimate."""
    rng = np.random.default_rng(7)
    transform = lidar_like_transform(rng, 2.0)
    corr, _ = patch_structured_correspondences(rng, transform)
    order = rng.permutation(len(corr))
    labels = rng.permutation(1000)[: corr.patch_index.max() + 1] * 3
    shuffled = Correspondences(
        corr.src_points[order],
        corr.tgt_points[order],
        corr.scores[order],
        labels[corr.patch_index[order]],
    )
    a, b = local_to_global_registration(corr), local_to_global_registration(shuffled)
    np.testing.assert_allclose(a.transform, b.transform, atol=1e-9)
    np.testing.assert_array_equal(a.inlier_mask[order], b.inlier_mask)


def test_fallback_without_qualifying_patches():
    """Every patch has < 3 correspondences: one global weighted Kabsch seeds the refinement,
    which then rejects the few gross outliers."""
    rng = np.random.default_rng(3)
    transform = lidar_like_transform(rng, -1.0)
    src = rng.uniform(SCENE_LOW, SCENE_HIGH, (200, 3))
    tgt = apply(transform, src) + rng.normal(scale=0.01, size=(200, 3))
    tgt[:5] += rng.normal(scale=3.0, size=(5, 3))
    corr = Correspondences(
        src.astype(np.float32),
        tgt.astype(np.float32),
        np.ones(200, np.float32),
        np.arange(200) // 2,
    )
    result = local_to_global_registration(corr)
    assert result.num_hypotheses == 0
    assert not result.inlier_mask[:5].any() and result.inlier_mask[5:].all()
    assert rotation_error_deg(result.transform, transform) < 0.1
    assert np.linalg.norm(result.transform[:3, 3] - transform[:3, 3]) < 0.05


def test_no_correspondences():
    empty = Correspondences(
        np.zeros((0, 3), np.float32),
        np.zeros((0, 3), np.float32),
        np.zeros(0, np.float32),
        np.zeros(0, np.int64),
    )
    result = local_to_global_registration(empty)
    np.testing.assert_array_equal(result.transform, np.eye(4))
    assert result.num_inliers == 0 and result.inlier_mask.shape == (0,)
