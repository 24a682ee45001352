"""BEV grid placement, occupancy against a naive loop, and patch index = pixel >> beta."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ugp_core.geometry import BEVConfig, bev_grid, bev_patch_index, bev_pixel_index, rasterize_bev

SETTINGS = settings(derandomize=True, max_examples=40, deadline=None)

configs = st.builds(
    BEVConfig,
    image_size=st.sampled_from([8, 33, 64]),
    resolution=st.sampled_from([0.25, 0.3, 1.0]),
    num_poolings=st.integers(0, 3),
)


def random_cloud(seed, n, extent):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-extent, extent, (n, 3)) + rng.uniform(-100, 100, 3)).astype(np.float32)


@SETTINGS
@given(
    seed=st.integers(0, 2**31), n=st.integers(1, 500), extent=st.floats(0.5, 40.0), config=configs
)
def test_occupancy_matches_naive_loop(seed, n, extent, config):
    points = random_cloud(seed, n, extent)
    grid = bev_grid(points, config)
    image = rasterize_bev(points, grid)
    expected = np.zeros((config.image_size, config.image_size), np.float32)
    for x, y, _ in points.astype(np.float64):
        u = math.floor((x - grid.origin[0]) / grid.resolution)
        v = math.floor((y - grid.origin[1]) / grid.resolution)
        if 0 <= u < config.image_size and 0 <= v < config.image_size:
            expected[v, u] = 1.0
    assert image.dtype == np.float32 and image.shape == expected.shape
    np.testing.assert_array_equal(image, expected)


@SETTINGS
@given(
    seed=st.integers(0, 2**31), n=st.integers(1, 300), extent=st.floats(0.5, 40.0), config=configs
)
def test_grid_is_centred_on_bbox_with_fixed_resolution(seed, n, extent, config):
    points = random_cloud(seed, n, extent)
    grid = bev_grid(points, config)
    xy = points[:, :2].astype(np.float64)
    centre = (xy.min(0) + xy.max(0)) / 2
    assert grid.resolution == config.resolution and grid.size == config.image_size
    np.testing.assert_allclose(grid.origin + config.image_size * config.resolution / 2, centre)


@SETTINGS
@given(
    seed=st.integers(0, 2**31), n=st.integers(1, 300), extent=st.floats(0.5, 40.0), config=configs
)
def test_pixel_index_clips_and_patch_is_pixel_shifted(seed, n, extent, config):
    points = random_cloud(seed, n, extent)
    grid = bev_grid(points, config)
    pixels = bev_pixel_index(points, grid)
    raw = np.floor((points[:, :2].astype(np.float64) - grid.origin) / grid.resolution)
    np.testing.assert_array_equal(pixels, np.clip(raw, 0, config.image_size - 1))
    assert pixels.dtype == np.int64 and pixels.shape == (n, 2)
    patches = bev_patch_index(points, grid, config.num_poolings)
    np.testing.assert_array_equal(patches, pixels // 2**config.num_poolings)
    # Drawn pixels are exactly where the unclipped index is inside the grid.
    inside = np.all((raw >= 0) & (raw < config.image_size), axis=1)
    image = rasterize_bev(points, grid)
    assert np.all(image[pixels[inside, 1], pixels[inside, 0]] == 1.0)


def test_same_scene_same_pixels_whatever_the_extent():
    # A far point widens the cloud's extent; with a fixed resolution the local structure keeps its
    # pixel size: pixel differences between scene points do not change (only the centre shifts).
    rng = np.random.default_rng(0)
    scene = rng.uniform(-10, 10, (200, 3)).astype(np.float32)
    config = BEVConfig(image_size=512, resolution=0.3)
    widened = np.vstack([scene, [[60.0, 0.0, 0.0]]]).astype(np.float32)
    a = bev_pixel_index(scene, bev_grid(scene, config))
    b = bev_pixel_index(widened, bev_grid(widened, config))[:-1]
    diffs = (b - a) - (b - a)[0]
    assert np.abs(diffs).max() <= 1  # floor of a shifted grid moves each point by at most 1 pixel
