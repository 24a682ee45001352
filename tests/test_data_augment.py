"""Augmentations and robustness variants: exact ground truth, rotation ranges, clipped noise,
FPS."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist

from ugp_core.data import (
    PAPER_VARIANTS,
    AugmentConfig,
    RegistrationPair,
    add_clipped_noise,
    apply_variant,
    augment_pair,
    farthest_point_sampling,
)
from ugp_core.data.augment import random_yaw_tilt_rotation
from ugp_core.geometry.se3 import apply_transform, random_transform


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 100_000))
def test_yaw_tilt_rotation_is_rigid_and_tilt_bounded(seed):
    rng = np.random.default_rng(seed)
    rotation = random_yaw_tilt_rotation(rng, max_tilt_deg=3.0)
    points = rng.normal(0, 20, (40, 3))
    np.testing.assert_allclose(pdist(points @ rotation.T), pdist(points), rtol=1e-9, atol=1e-9)
    assert np.isclose(np.linalg.det(rotation), 1.0)
    # Tilt: the rotated z axis stays within 3 * sqrt(2) degrees of vertical.
    assert np.degrees(np.arccos(np.clip(rotation[2, 2], -1, 1))) <= 3.0 * np.sqrt(2) + 1e-9


def test_yaw_covers_the_full_circle():
    rng = np.random.default_rng(0)
    yaws = np.array(
        [
            np.arctan2(r[1, 0], r[0, 0])
            for r in (random_yaw_tilt_rotation(rng, 3.0) for _ in range(2000))
        ]
    )
    counts, _ = np.histogram(yaws, bins=12, range=(-np.pi, np.pi))
    assert counts.min() > 2000 / 12 * 0.6  # every 30 degree sector is drawn about equally


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 100_000), rotated=st.sampled_from(["source", "target", "either"]))
def test_augment_pair_keeps_the_ground_truth_exact(seed, rotated):
    rng = np.random.default_rng(seed)
    source = rng.uniform(-50, 50, (300, 3)).astype(np.float32)
    truth = random_transform(rng, 10.0, max_angle_deg=30.0)
    pair = RegistrationPair(source, apply_transform(source, truth), truth, "s", 0, 1, 10.0)
    config = AugmentConfig(noise_sigma=0.0, rotated_cloud=rotated)
    out = augment_pair(pair, rng, config)
    np.testing.assert_allclose(apply_transform(out.source, out.transform), out.target, atol=5e-4)
    assert out.source.dtype == np.float32 and out.target.dtype == np.float32


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 100_000), sigma=st.sampled_from([0.01, 0.03, 0.05]))
def test_noise_is_gaussian_and_clipped_at_three_sigma(seed, sigma):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-10, 10, (20_000, 3))
    noise = add_clipped_noise(points, sigma, rng) - points
    assert np.abs(noise).max() <= 3 * sigma + 1e-12
    # Clipping at 3 sigma shrinks the standard deviation by only ~1.3 %.
    assert abs(noise.std() / sigma - 0.9866) < 0.03
    assert abs(noise.mean()) < 4 * sigma / np.sqrt(noise.size)


def test_farthest_point_sampling_picks_5000_distinct_well_spread_points():
    rng = np.random.default_rng(1)
    # A scan-like cloud: dense near the origin, sparse far away.
    radii = rng.exponential(15.0, 40_000)
    angles = rng.uniform(0, 2 * np.pi, 40_000)
    points = np.c_[radii * np.cos(angles), radii * np.sin(angles), rng.normal(0, 1, 40_000)].astype(
        np.float32
    )
    picked = farthest_point_sampling(points, 5000)
    assert picked.shape == (5000,) and len(np.unique(picked)) == 5000
    samples = points[picked]
    covering = cKDTree(samples).query(points)[0].max()
    separation = cKDTree(samples).query(samples, k=2)[0][:, 1].min()
    # Greedy FPS: every point is within the smallest separation of two picks (k-center property).
    assert covering <= separation + 1e-5
    random_covering = (
        cKDTree(points[rng.choice(len(points), 5000, replace=False)]).query(points)[0].max()
    )
    assert covering < 0.5 * random_covering
    assert np.array_equal(farthest_point_sampling(points[:100], 5000), np.arange(100))


def test_sparse_and_noise_variants():
    rng = np.random.default_rng(3)
    source = rng.uniform(-40, 40, (12_000, 3)).astype(np.float32)
    pair = RegistrationPair(source, source.copy(), np.eye(4), "s", 0, 1, 0.0)
    sparse = apply_variant(pair, PAPER_VARIANTS["sparse-5000"], rng)
    assert sparse.source.shape == sparse.target.shape == (5000, 3)
    assert cKDTree(source).query(sparse.source)[0].max() == 0.0  # a subset, no new points
    noisy = apply_variant(pair, PAPER_VARIANTS["noise-0.05"], rng)
    assert 0 < np.abs(noisy.source - source).max() <= 0.15 + 1e-5  # float32 rounding at 40 m
    np.testing.assert_array_equal(noisy.transform, pair.transform)
