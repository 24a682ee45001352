"""Refinement (ugp_core.pipeline.refine): ICP from a perturbed or a wrong start never returns a
transform with a lower overlap fitness than its start, and from a near start it converges."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from ugp_core.config import MatchingConfig
from ugp_core.data.analytic_scan import ScanConfig, analytic_scan
from ugp_core.geometry import grid_subsample
from ugp_core.geometry.se3 import (
    apply_transform,
    inverse_transform,
    make_transform,
    rotation_about_z,
)
from ugp_core.matching.refinement import TargetIndex
from ugp_core.metrics import registration_errors
from ugp_core.pipeline.refine import refine_transform

TRUTH = make_transform(rotation_about_z(np.deg2rad(25.0)), np.array([6.0, -3.0, 0.1]))


@pytest.fixture(scope="module")
def clouds():
    """Encoding stand-ins (see _stand_in): one scene at 0.6 m voxels, the
    source moved so that target ~= TRUTH @ source."""
    scene = analytic_scan(5, ScanConfig(num_azimuths=900, max_range=40.0))
    target = grid_subsample(scene, 0.6)
    source = apply_transform(grid_subsample(scene[::2], 0.6), inverse_transform(TRUTH))
    return (
        _stand_in(source.astype(np.float32)),
        _stand_in(target.astype(np.float32)),
    )


def _stand_in(points: np.ndarray) -> SimpleNamespace:
    """An Encoding stand-in with what refinement reads: fine_points and target_index."""
    return SimpleNamespace(fine_points=points, target_index=TargetIndex.build(points))


def _overlap_fitness(source: np.ndarray, target: np.ndarray, transform: np.ndarray) -> float:
    """Share of source points within the finest refinement radius of a target point."""
    distances, _ = cKDTree(target.astype(np.float64)).query(apply_transform(source, transform))
    return float(np.mean(distances < MatchingConfig().refine_radii[-1]))


def _perturbed(yaw_deg: float, shift: tuple[float, float]) -> np.ndarray:
    offset = make_transform(rotation_about_z(np.deg2rad(yaw_deg)), np.array([*shift, 0.0]))
    return offset @ TRUTH


@settings(max_examples=12, deadline=None)
@given(
    yaw=st.floats(-40.0, 40.0),
    dx=st.floats(-8.0, 8.0),
    dy=st.floats(-8.0, 8.0),
)
def test_refinement_never_lowers_the_overlap_fitness(clouds, yaw, dx, dy):
    source, target = clouds
    start = _perturbed(yaw, (dx, dy))
    result = refine_transform(source, target, start, MatchingConfig())
    assert result.fitness >= result.fitness_before
    assert result.fitness == pytest.approx(
        _overlap_fitness(source.fine_points, target.fine_points, result.transform)
    )
    assert result.fitness_before == pytest.approx(
        _overlap_fitness(source.fine_points, target.fine_points, start)
    )
    if not result.applied:
        np.testing.assert_array_equal(result.transform, start)


def test_refinement_converges_from_a_near_start(clouds):
    source, target = clouds
    start = _perturbed(1.5, (0.4, -0.3))
    result = refine_transform(source, target, start, MatchingConfig())
    rotation_error, translation_error = registration_errors(result.transform, TRUTH)
    assert result.applied and rotation_error < 0.1 and translation_error < 0.05
    assert 0.0 < result.translation_conditioning <= 1.0


def test_zero_iterations_only_verifies(clouds):
    """Without refinement the start is still verified: fitness and conditioning of the start."""
    source, target = clouds
    start = _perturbed(1.5, (0.4, -0.3))
    verified = refine_transform(source, target, start, MatchingConfig(refine_iterations=0))
    assert not verified.applied and verified.fitness == verified.fitness_before
    np.testing.assert_array_equal(verified.transform, start)
    assert verified.fitness == pytest.approx(
        _overlap_fitness(source.fine_points, target.fine_points, start)
    )
    refined = refine_transform(source, target, start, MatchingConfig())
    assert 0.0 < verified.translation_conditioning <= 1.0
    assert verified.translation_conditioning == pytest.approx(
        refined.translation_conditioning, abs=0.1
    )  # a 1.5 deg / 0.5 m offset barely changes which surfaces constrain the pose


def test_a_corridor_is_poorly_conditioned():
    """Two parallel walls and a floor constrain the translation along them only by the end
    wall's few points: the conditioning drops far below an open scene's."""
    rng = np.random.default_rng(0)
    along = rng.uniform(-30, 30, 4000)
    height = rng.uniform(0, 4, 4000)
    walls = np.column_stack([along, np.where(rng.random(4000) < 0.5, -5.0, 5.0), height])
    floor = np.column_stack([rng.uniform(-30, 30, 3000), rng.uniform(-5, 5, 3000), np.zeros(3000)])
    corridor = np.vstack([walls, floor]).astype(np.float32)
    box = np.vstack([corridor, corridor[:, [1, 0, 2]] * [6.0, 1 / 6.0, 1.0]]).astype(np.float32)
    conditioning = {}
    for name, points in (("corridor", corridor), ("box", box)):
        cloud = _stand_in(points)
        verified = refine_transform(cloud, cloud, np.eye(4), MatchingConfig(refine_iterations=0))
        conditioning[name] = verified.translation_conditioning
    assert conditioning["corridor"] < 0.05 < 0.3 < conditioning["box"]


def test_a_road_matched_onto_itself_is_not_sharp():
    """A street of walls, a floor and poles every 7 m: the true alignment loses the poles when
    shifted 1 m along the street (sharp), the alignment 10 m further on matches walls and floor
    only and loses nothing (not sharp), though both are poorly conditioned along the street."""
    rng = np.random.default_rng(0)
    along = rng.uniform(-40, 40, 6000)
    walls = np.column_stack(
        [along, np.where(rng.random(6000) < 0.5, -6.0, 6.0), rng.uniform(0, 4, 6000)]
    )
    floor = np.column_stack([rng.uniform(-40, 40, 4000), rng.uniform(-6, 6, 4000), np.zeros(4000)])
    poles = [
        np.column_stack(
            [np.full(60, x) + rng.normal(0, 0.05, 60), np.full(60, y), rng.uniform(0, 4, 60)]
        )
        for x in np.arange(-38.0, 40.0, 7.0)
        for y in (-4.5, 4.5)
    ]
    street = grid_subsample(np.vstack([walls, floor, *poles]).astype(np.float32), 0.3)
    cloud = _stand_in(street)
    verify = MatchingConfig(refine_iterations=0)
    true = refine_transform(cloud, cloud, np.eye(4), verify)
    shifted = make_transform(np.eye(3), np.array([10.0, 0.0, 0.0]))
    wrong = refine_transform(cloud, cloud, shifted, verify)
    assert true.translation_conditioning < 0.2 and wrong.translation_conditioning < 0.2
    # The poles are ~6 % of the points; the wrong alignment gains a little from the shift.
    assert wrong.alignment_sharpness < 0.01 < 0.04 < true.alignment_sharpness
    # Both are loose overall, so both measure the surfaces facing the street: the poles, at
    # their best fit only in the true alignment.
    assert true.facing_sharpness is not None and wrong.facing_sharpness is not None
    assert wrong.facing_sharpness < 0.1 < 0.5 < true.facing_sharpness


def test_facing_sharpness_is_measured_only_where_the_alignment_is_loose(clouds):
    """The open scene's true alignment is locked overall (alignment_sharpness >= 0.1): its
    facing sharpness is not measured."""
    source, target = clouds
    locked = refine_transform(source, target, TRUTH, MatchingConfig(refine_iterations=0))
    assert locked.alignment_sharpness >= 0.1
    assert locked.facing_sharpness is None
