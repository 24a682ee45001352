"""Local-to-global registration on synthetic, patch-structured correspondences."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from ugp_core.matching import Correspondences, local_to_global_registration

SCENE_LOW = np.array([-50.0, -50.0, -2.0])  # source-frame scene box (m)
SCENE_HIGH = np.array([50.0, 50.0, 8.0])
PATCH_RADIUS = 3.0  # a superpoint patch at the 4.8 m coarse level spans a few metres


def lidar_like_transform(rng, yaw, max_tilt_deg=5.0, max_translation=50.0):
    """Any yaw, small roll/pitch, translation of norm up to max_translation."""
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


def patch_structured_correspondences(rng, transform, num_corr=3000, num_patches=64, outlier_ratio=0.7, noise=0.015):
    """Correspondences grouped in patches the way coarse-to-fine matching produces them.

    Correct patch pairs: points from one local source region; most map through `transform`
    (plus `noise` per axis), the rest are local mismatches (a wrong point of the same patch).
    Wrong patch pairs: the target point is uniformly random in the target scene. Patches are made
    correct until exactly round((1 - outlier_ratio) * num_corr) inliers exist. Scores are
    uniform and independent of inlier status (no help from the network's confidence).
    Returns (Correspondences, inlier mask (C,) bool).
    """
    sizes = rng.multinomial(num_corr, np.full(num_patches, 1.0 / num_patches))
    inlier_budget = round((1.0 - outlier_ratio) * num_corr)
    src_parts, tgt_parts, inlier_parts = [], [], []
    for size in sizes:
        center = rng.uniform(SCENE_LOW, SCENE_HIGH)
        src = center + rng.uniform(-PATCH_RADIUS, PATCH_RADIUS, (size, 3))
        num_inliers = min(inlier_budget, int(round(size * rng.uniform(0.7, 1.0))))
        inlier_budget -= num_inliers
        if num_inliers > 0:
            wrong_point = center + rng.uniform(-PATCH_RADIUS, PATCH_RADIUS, (size, 3))
            tgt = apply(transform, np.concatenate([src[:num_inliers], wrong_point[num_inliers:]]))
            tgt[:num_inliers] += rng.normal(scale=noise, size=(num_inliers, 3))
        else:
            tgt = apply(transform, rng.uniform(SCENE_LOW, SCENE_HIGH, (size, 3)))
        src_parts.append(src)
        tgt_parts.append(tgt)
        inlier_parts.append(np.arange(size) < num_inliers)
    assert inlier_budget == 0
    corr = Correspondences(
        src_points=np.concatenate(src_parts).astype(np.float32),
        tgt_points=np.concatenate(tgt_parts).astype(np.float32),
        scores=rng.uniform(0.05, 1.0, num_corr).astype(np.float32),
        patch_index=np.repeat(np.arange(num_patches), sizes).astype(np.int64),
    )
    return corr, np.concatenate(inlier_parts)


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
        corr.src_points[order], corr.tgt_points[order], corr.scores[order], labels[corr.patch_index[order]]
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
        src.astype(np.float32), tgt.astype(np.float32), np.ones(200, np.float32), np.arange(200) // 2
    )
    result = local_to_global_registration(corr)
    assert result.num_hypotheses == 0
    assert not result.inlier_mask[:5].any() and result.inlier_mask[5:].all()
    assert rotation_error_deg(result.transform, transform) < 0.1
    assert np.linalg.norm(result.transform[:3, 3] - transform[:3, 3]) < 0.05


def test_no_correspondences():
    empty = Correspondences(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int64))
    result = local_to_global_registration(empty)
    np.testing.assert_array_equal(result.transform, np.eye(4))
    assert result.num_inliers == 0 and result.inlier_mask.shape == (0,)
