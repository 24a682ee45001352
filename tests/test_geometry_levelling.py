"""Levelling a scan (ground normal -> +z) and the frames it introduces in preprocessing."""

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from ugp_core.config import PreprocessConfig
from ugp_core.geometry import levelling_rotation, transform_from_euler
from ugp_core.geometry.levelling import MAX_TILT_DEG, MIN_TILT_DEG
from ugp_core.pipeline.encoding import Encoding
from ugp_core.preprocess import levelled_transform, preprocess_cloud

SETTINGS = settings(derandomize=True, max_examples=15, deadline=None)


def street(seed: int, num_ground: int = 20_000) -> np.ndarray:
    """(N, 3) float32: a road (ground 1.8 m below the sensor, 40 m around it) with two long walls
    and boxes on it: many cells' lowest return is not the road."""
    rng = np.random.default_rng(seed)
    radius = 40 * np.sqrt(rng.random(num_ground))
    angle = rng.uniform(0, 2 * np.pi, num_ground)
    ground = np.column_stack(
        [radius * np.cos(angle), radius * np.sin(angle), rng.normal(-1.8, 0.02, num_ground)]
    )
    wall_x = rng.uniform(-40, 40, (2, 6000))
    walls = [
        np.column_stack([x, np.full_like(x, side), rng.uniform(-1.2, 6.0, x.shape)])
        for x, side in zip(wall_x, (-9.0, 11.0), strict=True)
    ]
    centres = rng.uniform([-30, -8, -1.8], [30, 10, -1.8], (40, 3))
    boxes = (centres[:, None] + rng.uniform([-1, -1, 0.3], [1, 1, 2.5], (40, 60, 3))).reshape(-1, 3)
    return np.concatenate([ground, *walls, boxes]).astype(np.float32)


def tilt_transform(roll: float, pitch: float) -> np.ndarray:
    """(4, 4): rolls and pitches (deg) a cloud about the sensor."""
    return transform_from_euler(np.radians(roll), np.radians(pitch), 0.0)


def tilted(points: np.ndarray, roll: float, pitch: float) -> tuple[np.ndarray, np.ndarray]:
    """The cloud rolled/pitched by (roll, pitch) deg about the sensor, and that (3, 3) rotation."""
    rotation = tilt_transform(roll, pitch)[:3, :3]
    return (points @ rotation.T).astype(np.float32), rotation


def tilt_deg(rotation: np.ndarray) -> float:
    """Angle (deg) between the z axis and its image."""
    return float(np.degrees(np.arccos(np.clip(rotation[2, 2], -1.0, 1.0))))


@SETTINGS
@given(
    seed=st.integers(0, 2**31),
    roll=st.floats(-6.0, 6.0),
    pitch=st.floats(-6.0, 6.0),
)
@example(seed=0, roll=0.5, pitch=0.5)  # just over MIN_TILT_DEG
def test_levelling_undoes_a_tilt_without_adding_yaw(seed, roll, pitch):
    cloud, tilt = tilted(street(seed), roll, pitch)
    rotation = levelling_rotation(cloud)
    if tilt_deg(tilt) < MIN_TILT_DEG + 0.1:  # the fit's noise decides near the threshold
        return
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-9)
    # The road is horizontal again, by the smallest rotation: about a horizontal axis (no yaw).
    axis = np.array([rotation[2, 1] - rotation[1, 2], rotation[0, 2] - rotation[2, 0]])
    assert abs(rotation[1, 0] - rotation[0, 1]) < 1e-9 * max(1.0, np.linalg.norm(axis))
    up = (rotation @ tilt)[:, 2]
    assert np.degrees(np.arccos(up[2])) < 0.15
    levelled = cloud @ rotation.T
    road = levelled[np.abs(levelled[:, 2] + 1.8) < 0.5]
    assert np.std(road[:, 2]) < 0.05


def test_scans_tilted_less_than_the_minimum_stay_as_they_are():
    np.testing.assert_array_equal(levelling_rotation(street(3)), np.eye(3))
    slight, _ = tilted(street(3), 0.3, -0.2)
    np.testing.assert_array_equal(levelling_rotation(slight), np.eye(3))


@pytest.mark.parametrize(
    "cloud",
    [
        np.zeros((0, 3), np.float32),
        # no ground: a cloud of floating points
        np.random.default_rng(1).uniform([-30, -30, 0], [30, 30, 20], (5000, 3)).astype(np.float32),
        # a ground far steeper than any mount: not a road scan, left alone
        tilted(street(2), 0.0, 3 * MAX_TILT_DEG)[0],
        # everything inside the ego vehicle's radius
        np.random.default_rng(2).uniform(-1, 1, (500, 3)).astype(np.float32),
    ],
    ids=["empty", "no-ground", "too-steep", "ego-only"],
)
def test_no_trustworthy_ground_gives_the_identity(cloud):
    np.testing.assert_array_equal(levelling_rotation(cloud), np.eye(3))


def test_levelling_is_deterministic_and_order_free():
    cloud, _ = tilted(street(5), 2.0, -3.0)
    permuted = cloud[np.random.default_rng(0).permutation(len(cloud))]
    first = levelling_rotation(cloud)
    np.testing.assert_array_equal(first, levelling_rotation(cloud))
    np.testing.assert_allclose(first, levelling_rotation(permuted), atol=1e-12)


def test_network_sees_a_level_cloud_and_the_encoding_the_raw_frame():
    cloud, _ = tilted(street(7), 3.0, -2.0)
    inputs = preprocess_cloud(cloud, PreprocessConfig())
    assert tilt_deg(inputs.levelling) > 3.0
    stage0 = inputs.pyramid.points[0]
    road = stage0[np.abs(stage0[:, 2] + 1.8) < 0.5]
    assert np.std(road[:, 2]) < 0.06  # tilted by 3.6 deg, the road would span metres
    m, n1 = len(inputs.superpoints), len(inputs.fine_points)
    encoding = Encoding.from_cloud_inputs(
        inputs, np.zeros((m, 4), np.float32), np.zeros((n1, 4), np.float32)
    )
    # Back in the raw frame: every fine point is a voxel mean of raw points.
    distances, _ = cKDTree(cloud).query(encoding.fine_points)
    assert np.max(distances) < 0.6 * 1.5  # stage-1 voxel 0.6 m: a mean lies within its voxel
    off = PreprocessConfig(level_ground=False)
    np.testing.assert_array_equal(preprocess_cloud(cloud, off).levelling, np.eye(3))


def test_levelled_transform_maps_the_levelled_source_onto_the_levelled_target():
    scene = street(11)  # in the (level) source sensor's frame
    target_pose = transform_from_euler(0.0, 0.0, np.radians(25.0), (6.0, -1.0, 0.0))
    src_tilt, tgt_tilt = tilt_transform(2.0, 3.0), tilt_transform(-1.0, 1.0)
    source = scene @ src_tilt[:3, :3].T
    in_target = (scene - target_pose[:3, 3]) @ target_pose[:3, :3]
    target = in_target @ tgt_tilt[:3, :3].T
    raw_truth = tgt_tilt @ np.linalg.inv(target_pose) @ np.linalg.inv(src_tilt)
    config = PreprocessConfig()
    src = preprocess_cloud(source.astype(np.float32), config)
    tgt = preprocess_cloud(target.astype(np.float32), config)
    levelled = levelled_transform(raw_truth, src, tgt)
    # Between the levelled frames the pair differs by a yaw and a translation only ...
    assert tilt_deg(levelled[:3, :3]) < 0.2
    # ... and it carries the levelled source's points onto the levelled target's.
    mapped = src.pyramid.points[0] @ levelled[:3, :3].T + levelled[:3, 3]
    distances, _ = cKDTree(tgt.pyramid.points[0]).query(mapped)
    assert np.median(distances) < 0.3
