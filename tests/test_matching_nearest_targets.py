"""NearestTargets (ugp_core.matching.refinement): re-querying only the points whose nearest
target may have changed gives exactly what a fresh KD-tree query gives, for small and large
moves, at every radius up to its bound; and ICP through it matches ICP with fresh queries."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from ugp_core.geometry.kdtree import KDTree
from ugp_core.geometry.se3 import apply_transform, make_transform, rotation_about_z
from ugp_core.matching.refinement import NearestTargets, TargetIndex, point_to_plane_icp

BOUND = 1.5


def _fresh(
    tree: cKDTree | KDTree, moved: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    distances, nearest = tree.query(moved, distance_upper_bound=radius)
    return np.isfinite(distances), nearest


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    steps=st.lists(
        st.tuples(st.floats(0.0, 0.4), st.sampled_from([0.3, 0.6, 1.2, BOUND])),
        min_size=1,
        max_size=8,
    ),
)
def test_tracked_queries_equal_fresh_queries(seed, steps):
    rng = np.random.default_rng(seed)
    target = rng.uniform(-10, 10, (600, 3))
    source = rng.uniform(-12, 12, (500, 3))  # some points far from every target point
    tree = cKDTree(target)  # an independent reference
    tracker = NearestTargets(KDTree(target), BOUND)
    moved = source.copy()
    for scale, radius in steps:
        # Moves of every size: most points a little, some not at all, a few far.
        moved = moved + rng.normal(0.0, scale, moved.shape) * (rng.random((len(moved), 1)) < 0.7)
        close, nearest = tracker.query(moved, radius)
        expected_close, expected_nearest = _fresh(tree, moved, radius)
        np.testing.assert_array_equal(close, expected_close)
        np.testing.assert_array_equal(nearest[close], expected_nearest[expected_close])


def test_a_radius_beyond_the_bound_is_refused():
    tracker = NearestTargets(KDTree(np.zeros((3, 3))), 1.0)
    with pytest.raises(ValueError, match="bound"):
        tracker.query(np.zeros((2, 3)), 1.5)


def test_icp_through_the_tracker_equals_icp_with_fresh_queries():
    """The ICP loop of main (one fresh bounded query per step), written out, against
    point_to_plane_icp: same transform and fitness."""
    rng = np.random.default_rng(3)
    ground = np.column_stack([rng.uniform(-20, 20, (3000, 2)), rng.normal(0, 0.02, 3000)])
    along, height = rng.uniform(-20, 20, 1500), rng.uniform(0, 5, 1500)
    wall = np.column_stack([along, np.full(1500, 8.0), height])
    target = np.vstack([ground, wall, wall[:, [1, 0, 2]]])
    start = make_transform(rotation_about_z(np.deg2rad(3.0)), np.array([0.4, -0.3, 0.05]))
    source = target[::2]
    index = TargetIndex.build(target)
    result = point_to_plane_icp(source, target, start, (1.2, 0.6), 10, index.tree, index.normals)
    fresh = _icp_with_fresh_queries(source, index, start, (1.2, 0.6), 10)
    np.testing.assert_allclose(result.transform, fresh[0], atol=1e-12)
    assert result.fitness == fresh[1] > 0.9


def _icp_with_fresh_queries(source, index, transform, radii, iterations):
    from ugp_core.matching.refinement import STEP_TOLERANCE, _as_transform, _plane_system, _step

    target = index.tree.data
    for radius in radii:
        for _ in range(iterations):
            moved = apply_transform(source, transform)
            close, nearest = _fresh(index.tree, moved, radius)
            jacobian, residual, hessian = _plane_system(
                moved[close], target[nearest[close]], index.normals[nearest[close]]
            )
            update = _step(jacobian, residual, hessian)
            transform = _as_transform(update) @ transform
            if np.abs(update).max() < STEP_TOLERANCE:
                break
    close, _ = _fresh(index.tree, apply_transform(source, transform), radii[-1])
    return transform, float(close.mean())
