"""Corridor search (ugp_core.matching.corridor_search): on a straight street whose ground and
walls fit equally well anywhere along it, an alignment held in place is moved to where the poles
and trunks line up, and a right alignment stays where it is."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from ugp_core.config import MatchingConfig
from ugp_core.geometry import grid_subsample
from ugp_core.geometry.se3 import make_transform
from ugp_core.matching.corridor_search import (
    search_corridor,
    structure_overlap,
    upright_points,
)
from ugp_core.matching.refinement import TargetIndex
from ugp_core.pipeline.refine import CORRIDOR_TRIGGER, refine_transform, relocate_along_road

DRIVEN = 12.0  # m along x from the source's sensor to the target's
POLES = 80


def _street(seed: int) -> np.ndarray:
    """(N, 3) world points of a straight street along x: ground, facades at y = +-9 m with gaps
    and poles at irregular x on both kerbs (what pins the position along x)."""
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.arange(-60.0, 72.0, 0.5), np.arange(-9.0, 9.01, 0.5))
    ground = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, -1.8)])
    walls = []
    for side in (-9.0, 9.0):  # facades of 10-25 m with 3-8 m gaps
        start = -60.0
        while start < 72.0:
            length = rng.uniform(10.0, 25.0)
            wx, wz = np.meshgrid(np.arange(start, start + length, 0.25), np.arange(-1.8, 4.0, 0.25))
            walls.append(np.column_stack([wx.ravel(), np.full(wx.size, side), wz.ravel()]))
            start += length + rng.uniform(3.0, 8.0)
    poles = []
    for pole_x in rng.uniform(-60.0, 72.0, POLES):
        side = rng.choice([-6.0, 6.0])
        angles = np.linspace(0.0, 2.0 * np.pi, 12, endpoint=False)
        for z in np.arange(-1.8, 3.0, 0.2):
            ring = np.column_stack(
                [pole_x + 0.2 * np.cos(angles), side + 0.2 * np.sin(angles), np.full(12, z)]
            )
            poles.append(ring)
    world = np.vstack([ground, *walls, *poles])
    # Off any lattice: points on voxel boundaries would flip voxels at the slightest shift.
    return world + rng.normal(0.0, 0.03, world.shape)


def _scan(world: np.ndarray, sensor_x: float, seed: int) -> np.ndarray:
    """(M, 3) float32 points within 35 m of a sensor at (sensor_x, 0, 0), in its frame, thinned
    with range as a spinning sensor's returns are (dense near the sensor, sparse far)."""
    rng = np.random.default_rng(seed)
    local = world - np.array([sensor_x, 0.0, 0.0])
    distance = np.linalg.norm(local[:, :2], axis=1)
    keep = (distance < 35.0) & (rng.random(len(local)) < np.clip(6.0 / (distance + 1.0), 0.1, 1))
    return grid_subsample(local[keep], 0.3).astype(np.float32)


@pytest.fixture(scope="module")
def street():
    world = _street(3)
    source, target = _scan(world, 0.0, 1), _scan(world, DRIVEN, 2)
    truth = make_transform(np.eye(3), np.array([-DRIVEN, 0.0, 0.0]))  # target = truth @ source
    return source, TargetIndex.build(source), target, TargetIndex.build(target), truth


def _search(street, start: np.ndarray):
    source, source_index, _, target_index, _ = street
    matching = MatchingConfig()
    return search_corridor(
        source,
        source_index.normals,
        target_index.tree,
        target_index.normals,
        start,
        np.array([1.0, 0.0, 0.0]),
        matching.refine_radii,
        matching.refine_iterations,
    )


def test_upright_points_keep_walls_and_poles_not_ground(street):
    source, source_index, *_ = street
    upright = upright_points(source, source_index.normals)
    assert 0 < len(upright) < len(source)
    road = (source[:, 2] < -1.7) & (np.abs(source[:, 1]) < 5.0)  # ground away from kerbs
    upright_road = upright[(upright[:, 2] < -1.7) & (np.abs(upright[:, 1]) < 5.0)]
    assert len(upright_road) < 0.01 * road.sum()
    on_walls = np.abs(np.abs(upright[:, 1]) - 9.0) < 0.1
    assert on_walls.mean() > 0.5


def test_structure_overlap_peaks_at_the_truth_not_in_place(street):
    source, source_index, target, target_index, truth = street
    src_up = upright_points(source, source_index.normals)
    tgt_up = upright_points(target, target_index.normals)
    at_truth = structure_overlap(src_up, tgt_up, truth, 0.5)
    in_place = structure_overlap(src_up, tgt_up, np.eye(4), 0.5)
    assert at_truth > 1.5 * in_place
    assert structure_overlap(src_up[:0], tgt_up, truth, 0.5) == 0.0


def test_an_alignment_held_in_place_moves_to_the_truth(street):
    *_, truth = street
    result = _search(street, np.eye(4))
    assert result.moved
    assert result.shift == pytest.approx(-DRIVEN, abs=1.0)
    assert np.linalg.norm(result.transform[:3, 3] - truth[:3, 3]) < 0.2
    assert result.overlap > result.overlap_before


def test_a_right_alignment_stays(street):
    *_, truth = street
    result = _search(street, truth)
    assert not result.moved and result.shift == 0.0
    np.testing.assert_array_equal(result.transform, truth)
    assert result.overlap == result.overlap_before


def test_relocation_moves_only_a_loose_alignment(street):
    source, source_index, target, target_index, truth = street
    encodings = [
        SimpleNamespace(fine_points=points, target_index=index)
        for points, index in ((source, source_index), (target, target_index))
    ]
    held = relocate_along_road(*encodings, np.eye(4), MatchingConfig())
    assert held is not None and held.applied
    assert held.corridor_shift == pytest.approx(-DRIVEN, abs=1.0)
    assert np.linalg.norm(held.transform[:3, 3] - truth[:3, 3]) < 0.2
    # The move is kept only because the moved alignment is locked along the street.
    assert held.alignment_sharpness >= CORRIDOR_TRIGGER
    at_truth = refine_transform(*encodings, truth, MatchingConfig())
    assert held.fitness == pytest.approx(at_truth.fitness, abs=0.02)
    assert relocate_along_road(*encodings, truth, MatchingConfig()) is None
