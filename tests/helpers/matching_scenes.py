"""Synthetic correspondences for the estimator tests (LGR, RANSAC), numpy only. Holds no tests.

Points live in a source-frame scene box; a lidar-like transform (any yaw, small roll/pitch)
maps them into the target frame (target ~= T @ source). Inliers come in local patches, as
coarse-to-fine matching produces them.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ugp_core.matching import Correspondences

SCENE_LOW = np.array([-50.0, -50.0, -2.0])  # source-frame scene box (m)
SCENE_HIGH = np.array([50.0, 50.0, 8.0])
PATCH_RADIUS = 3.0  # a superpoint patch at the 4.8 m coarse level spans a few metres


def lidar_like_transform(rng, yaw, max_tilt_deg=5.0, max_translation=50.0):
    """Any yaw, small roll/pitch, translation of norm up to max_translation."""
    tilt = rng.uniform(-max_tilt_deg, max_tilt_deg, 2)
    transform = np.eye(4)
    transform[:3, :3] = Rotation.from_euler(
        "zyx", [np.degrees(yaw), *tilt], degrees=True
    ).as_matrix()
    direction = rng.normal(size=3)
    transform[:3, 3] = direction / np.linalg.norm(direction) * rng.uniform(0.0, max_translation)
    return transform


def apply(transform, points):
    return points @ transform[:3, :3].T + transform[:3, 3]


def rotation_error_deg(a, b):
    cos = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def patch_structured_correspondences(
    rng, transform, num_corr=3000, num_patches=64, outlier_ratio=0.7, noise=0.015
):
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


def clustered_correspondences(
    rng, transform, num_corr=3000, outlier_ratio=0.9, num_clusters=10, noise=0.015
):
    """Inliers in a few local clusters (as matched patches give them), noisy by `noise` per axis;
    outliers pair a random source point with a random target point of the scene. Shuffled.
    Returns (src (C,3) float32, tgt (C,3) float32, inlier mask (C,) bool)."""
    num_inliers = round((1.0 - outlier_ratio) * num_corr)
    centers = rng.uniform(SCENE_LOW, SCENE_HIGH, (num_clusters, 3))
    inlier_src = centers[rng.integers(0, num_clusters, num_inliers)]
    inlier_src = inlier_src + rng.uniform(-PATCH_RADIUS, PATCH_RADIUS, (num_inliers, 3))
    inlier_tgt = apply(transform, inlier_src) + rng.normal(scale=noise, size=(num_inliers, 3))
    outlier_src = rng.uniform(SCENE_LOW, SCENE_HIGH, (num_corr - num_inliers, 3))
    outlier_tgt = apply(transform, rng.uniform(SCENE_LOW, SCENE_HIGH, (num_corr - num_inliers, 3)))
    order = rng.permutation(num_corr)
    src = np.concatenate([inlier_src, outlier_src])[order]
    tgt = np.concatenate([inlier_tgt, outlier_tgt])[order]
    return (
        src.astype(np.float32),
        tgt.astype(np.float32),
        (np.arange(num_corr) < num_inliers)[order],
    )
