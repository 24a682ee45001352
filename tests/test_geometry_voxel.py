"""grid_subsample equals per-voxel means from a naive dict loop, in voxel-key order."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ugp_core.geometry import grid_subsample

SETTINGS = settings(derandomize=True, max_examples=40, deadline=None)


def naive_grid_subsample(points, voxel_size):
    sums, counts = {}, {}
    for p in points.astype(np.float64):
        key = tuple(math.floor(c / voxel_size) for c in p)
        sums[key] = sums.get(key, 0.0) + p
        counts[key] = counts.get(key, 0) + 1
    keys = sorted(sums)
    return np.array([sums[k] / counts[k] for k in keys]).reshape(-1, 3), keys


def random_cloud(seed, n, extent, offset):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-extent, extent, (n, 3)) + offset).astype(np.float32)


@SETTINGS
@given(
    seed=st.integers(0, 2**31),
    n=st.integers(1, 400),
    extent=st.sampled_from([0.5, 3.0, 20.0]),
    offset=st.sampled_from([0.0, -250.0, 1000.0]),
    voxel=st.sampled_from([0.1, 0.3, 1.0, 2.5]),
)
def test_equals_naive_per_voxel_means(seed, n, extent, offset, voxel):
    points = random_cloud(seed, n, extent, offset)
    expected, _ = naive_grid_subsample(points, voxel)
    result = grid_subsample(points, voxel)
    assert result.dtype == np.float32
    assert result.shape == expected.shape
    np.testing.assert_allclose(result, expected.astype(np.float32), rtol=1e-6, atol=1e-6)


@SETTINGS
@given(seed=st.integers(0, 2**31), n=st.integers(1, 300), voxel=st.sampled_from([0.3, 1.0]))
def test_output_order_is_independent_of_input_order(seed, n, voxel):
    # Quantised coordinates give many points per voxel, so the permutation changes summation order.
    rng = np.random.default_rng(seed)
    points = (rng.integers(-20, 20, (n, 3)) * 0.17).astype(np.float32)
    shuffled = points[rng.permutation(n)]
    np.testing.assert_allclose(
        grid_subsample(shuffled, voxel), grid_subsample(points, voxel), atol=1e-6
    )


def test_huge_extent_uses_exact_row_sort():
    # Extent / voxel ~ 1e10 per axis overflows a packed int64 key: the lexsort path must agree.
    points = np.array(
        [[5e5, -5e5, 1.0], [-5e5, 5e5, 2.0], [5e5, -5e5, 1.0], [0.0, 0.0, -3.0]], dtype=np.float32
    )
    expected, _ = naive_grid_subsample(points, 1e-4)
    np.testing.assert_allclose(grid_subsample(points, 1e-4), expected.astype(np.float32))


def test_points_in_one_voxel_collapse_to_their_mean():
    points = np.array([[0.01, 0.02, 0.03], [0.2, 0.1, 0.0], [0.29, 0.29, 0.29]], dtype=np.float32)
    np.testing.assert_allclose(
        grid_subsample(points, 0.3), points.mean(0, keepdims=True), rtol=1e-6
    )


def test_empty_input_gives_empty_output():
    assert grid_subsample(np.zeros((0, 3), np.float32), 0.3).shape == (0, 3)
