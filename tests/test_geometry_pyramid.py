"""Pyramid invariants and neighbour-limit calibration against brute force."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ugp_core.geometry import (
    PyramidConfig,
    build_pyramid,
    calibrate_neighbor_limits,
    grid_subsample,
    radius_neighbors,
)

SETTINGS = settings(derandomize=True, max_examples=25, deadline=None)


def small_config(limits=(6, 7, 8, 9)):
    # 4 stages over a ~10 m cloud so every stage keeps several points.
    return PyramidConfig(voxel_size=0.5, num_stages=4, radius_scale=2.5, neighbor_limits=limits)


def random_cloud(seed, n):
    rng = np.random.default_rng(seed)
    ground = rng.uniform([-6, -6, -0.2], [6, 6, 0.2], (n, 3))
    return ground.astype(np.float32)


def pairwise(a, b):
    return np.linalg.norm(a[:, None].astype(np.float64) - b[None].astype(np.float64), axis=2)


@SETTINGS
@given(seed=st.integers(0, 2**31), n=st.integers(1, 600))
def test_pyramid_invariants(seed, n):
    config = small_config()
    points = random_cloud(seed, n)
    pyramid = build_pyramid(points, config)
    S = config.num_stages
    assert len(pyramid.points) == len(pyramid.neighbors) == S
    assert len(pyramid.subsampling) == len(pyramid.upsampling) == S - 1
    np.testing.assert_array_equal(pyramid.points[0], grid_subsample(points, config.voxel(0)))
    for s in range(S):
        stage = pyramid.points[s]
        assert stage.dtype == np.float32 and stage.ndim == 2 and stage.shape[1] == 3
        if s > 0:
            assert len(stage) <= len(pyramid.points[s - 1])
            np.testing.assert_array_equal(
                stage, grid_subsample(pyramid.points[s - 1], config.voxel(s))
            )
        neighbors = pyramid.neighbors[s]
        assert neighbors.shape == (len(stage), config.neighbor_limits[s])
        assert neighbors.dtype == np.int64
        assert neighbors.min() >= 0 and neighbors.max() <= len(stage)
        # Padding only after the real neighbours; each point is its own nearest neighbour.
        is_pad = neighbors == len(stage)
        assert np.all(is_pad[:, 1:] >= is_pad[:, :-1])
        np.testing.assert_array_equal(neighbors[:, 0], np.arange(len(stage)))
        np.testing.assert_array_equal(
            neighbors, radius_neighbors(stage, stage, config.radius(s), config.neighbor_limits[s])
        )
    for s in range(S - 1):
        fine, coarse = pyramid.points[s], pyramid.points[s + 1]
        sub = pyramid.subsampling[s]
        assert sub.shape == (len(coarse), config.neighbor_limits[s]) and sub.dtype == np.int64
        assert sub.min() >= 0 and sub.max() <= len(fine)
        np.testing.assert_array_equal(
            sub, radius_neighbors(coarse, fine, config.radius(s), config.neighbor_limits[s])
        )
        # Every coarse point is the mean of fine points within one coarse voxel, so it has a real
        # fine neighbour well within radius(s).
        assert np.all(sub[:, 0] < len(fine))
        up = pyramid.upsampling[s]
        assert up.shape == (len(fine),) and up.dtype == np.int64
        assert up.min() >= 0 and up.max() < len(coarse)
        dists = pairwise(fine, coarse)
        np.testing.assert_allclose(dists[np.arange(len(fine)), up], dists.min(axis=1), atol=1e-9)


def test_default_config_matches_spec():
    config = PyramidConfig()
    assert [config.voxel(s) for s in range(5)] == pytest.approx([0.3, 0.6, 1.2, 2.4, 4.8])
    assert config.radius(0) == pytest.approx(4.25 * 0.3)
    assert len(config.neighbor_limits) == config.num_stages == 5


def test_input_grid_coarsens_stage_zero_alone():
    config = PyramidConfig(input_voxel_size=0.5)
    assert [config.voxel(s) for s in range(5)] == pytest.approx([0.5, 0.6, 1.2, 2.4, 4.8])
    # Radii (and the KPConv sigmas, from scale) keep the stage scale, so weights carry over.
    assert [config.radius(s) for s in range(5)] == pytest.approx(
        [PyramidConfig().radius(s) for s in range(5)]
    )
    rng = np.random.default_rng(3)
    cloud = (rng.random((20000, 3)) * [10.0, 10.0, 1.0]).astype(np.float32)
    coarse, fine = build_pyramid(cloud, config), build_pyramid(cloud, PyramidConfig())
    assert len(coarse.points[0]) < 0.5 * len(fine.points[0])
    keys = np.unique(np.floor(coarse.points[0] / 0.5), axis=0)
    assert len(keys) == len(coarse.points[0])  # one point per 0.5 m voxel
    for bad in (0.0, 0.6, 1.0):
        with pytest.raises(ValueError, match="input_voxel_size"):
            PyramidConfig(input_voxel_size=bad)


def test_config_rejects_wrong_number_of_limits():
    with pytest.raises(ValueError, match="one entry per stage"):
        PyramidConfig(neighbor_limits=(10, 10))


@SETTINGS
@given(
    seeds=st.lists(st.integers(0, 2**31), min_size=1, max_size=3),
    percentile=st.sampled_from([50.0, 80.0, 95.0, 100.0]),
)
def test_calibration_is_the_percentile_of_brute_force_counts(seeds, percentile):
    config = small_config(limits=(1, 1, 1, 1))  # ignored by calibration
    clouds = [random_cloud(seed, 300) for seed in seeds]
    limits = calibrate_neighbor_limits(clouds, config, percentile=percentile)
    assert len(limits) == config.num_stages and all(isinstance(k, int) and k >= 1 for k in limits)
    for s in range(config.num_stages):
        counts = []
        for cloud in clouds:
            stage = grid_subsample(cloud, config.voxel(0))
            for level in range(1, s + 1):
                stage = grid_subsample(stage, config.voxel(level))
            counts.append((pairwise(stage, stage) <= config.radius(s)).sum(axis=1))
        expected = np.percentile(np.concatenate(counts), percentile, method="higher")
        assert limits[s] == int(expected)
