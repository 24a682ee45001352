"""The product recipe's data: beam tables, randomised sensors, ego occlusion, the simulated
stream."""

from __future__ import annotations

import numpy as np
import pytest

from helpers.ci_guard import require_module

require_module("open3d")

from scipy.spatial import cKDTree  # noqa: E402

from ugp_core.data import SENSORS  # noqa: E402
from ugp_core.data.raycast import ego_body_hits  # noqa: E402
from ugp_core.data.sensor_variants import SensorVariation, randomized_sensor  # noqa: E402
from ugp_core.data.sequence import SimulatedDrive, SimulationSpec  # noqa: E402
from ugp_core.data.synthetic_pairs import (  # noqa: E402
    HELD_OUT_SENSORS,
    TRAIN_SENSORS,
    VALIDATION_STYLES,
    SyntheticPairConfig,
    SyntheticPairs,
    frames_apart,
    validation_pairs,
)
from ugp_core.data.world import STYLES  # noqa: E402
from ugp_core.geometry.se3 import apply_transform, make_transform  # noqa: E402
from ugp_core.train.settings import TrainConfig, get_train_config  # noqa: E402

pytestmark = pytest.mark.torch


def _share_within(pair, radius: float = 0.3) -> float:
    """Share of source points off the ground with a target point within radius under the GT."""
    structure = pair.source[pair.source[:, 2] > -1.0]
    distances, _ = cKDTree(pair.target).query(
        apply_transform(structure, pair.transform), distance_upper_bound=radius
    )
    return float(np.mean(distances < radius))


@pytest.mark.parametrize("name", ["vlp32c", "os1-64", "os1-128", "pandar64"])
def test_new_beam_tables_span_their_datasheet_fields(name):
    sensor = SENSORS[name]
    elevations = np.asarray(sensor.elevations_deg)
    assert np.all(np.diff(elevations) < 0)  # top beam first, no duplicates
    expected = {
        "vlp32c": (32, 15.0, -25.0),
        "os1-64": (64, 16.6, -16.6),
        "os1-128": (128, 22.5, -22.5),
        "pandar64": (64, 15.0, -25.0),
    }[name]
    assert (sensor.num_beams, elevations.max(), elevations.min()) == expected


def test_non_uniform_tables_are_dense_near_the_horizon():
    # band: the lower beam of each gap lies in it (the gap above 2.0 deg is already sparse)
    for name, band in (("pandar64", (-6.0, 1.9)), ("vlp32c", (-4.0, 1.5))):
        gaps = -np.diff(np.asarray(SENSORS[name].elevations_deg))
        centre = np.asarray(SENSORS[name].elevations_deg[1:])
        inside = (centre >= band[0]) & (centre <= band[1])
        assert gaps[inside].max() < 0.5 < gaps[~inside].max()


def test_randomized_sensors_stay_in_their_ranges_and_are_deterministic():
    variation = SensorVariation()
    base = SENSORS["hdl64"]
    variants = [randomized_sensor(base, np.random.default_rng(k)) for k in range(40)]
    assert randomized_sensor(base, np.random.default_rng(3)) == variants[3]
    heights = [v.mount_height for v in variants]
    assert min(heights) >= variation.mount_height[0] and max(heights) <= variation.mount_height[1]
    assert max(np.abs(v.mount_tilt_deg).max() for v in variants) <= variation.max_tilt_deg
    assert {v.num_beams for v in variants} == {32, 64}  # halved or kept
    for v in variants:
        assert len(v.beam_loss()) == v.num_beams and v.ego_box[2] < v.mount_height
    assert len({v.azimuth_resolution_deg for v in variants}) == len(variants)


def test_ego_body_hides_steep_rays_only():
    sensor = SENSORS["hdl64"]
    down = np.array([[0.0, 0.0, -1.0]])
    level = np.array([[1.0, 0.0, 0.0]])
    steep_forward = np.array([[np.cos(np.radians(24.8)), 0.0, -np.sin(np.radians(24.8))]])
    steep_sideways = np.array([[0.0, np.cos(np.radians(24.8)), -np.sin(np.radians(24.8))]])
    hits = ego_body_hits(np.concatenate([down, level, steep_forward, steep_sideways]), sensor)
    # The bonnet (2.25 m ahead, 0.53 m below) hides a -24.8 deg beam; 0.9 m to the side it clears.
    assert hits.tolist() == [True, False, True, False]


def test_a_blocked_sector_hides_its_azimuths_in_the_scan():
    base = SENSORS["os1-64"]
    sensor = type(base)(**{**base.__dict__, "blocked_sector_deg": (170.0, 60.0)})
    directions, _ = sensor.ray_directions()
    azimuth = np.degrees(np.arctan2(directions[:, 1], directions[:, 0]))
    blocked = sensor.blocked(directions)
    # 140-200 deg: the sector wraps through +-180.
    inside = (azimuth > 140.5) | (azimuth < -160.5)
    outside = (azimuth < 139.5) & (azimuth > -159.5)
    assert blocked[inside].all() and not blocked[outside].any()
    scan = SimulatedDrive(SimulationSpec("boulevard", "os1-64", 2, 5), sensor=sensor).scan(0)
    scan_azimuth = np.degrees(np.arctan2(scan.points[:, 1], scan.points[:, 0]))
    in_sector = (scan_azimuth > 141.0) | (scan_azimuth < -161.0)
    assert not in_sector.any() and len(scan.points) > 10_000


def test_variants_block_a_sector_some_of_the_time():
    variation = SensorVariation()
    variants = [randomized_sensor(SENSORS["vlp16"], np.random.default_rng(k)) for k in range(60)]
    blocked = [v.blocked_sector_deg for v in variants if v.blocked_sector_deg]
    assert 0.1 < len(blocked) / len(variants) < 0.5  # p = 0.3
    low, high = variation.blocked_sector_width_deg
    assert all(low <= width <= high for _, width in blocked)


def test_variants_thin_the_far_field_and_filter_like_keyframes_some_of_the_time():
    variation = SensorVariation()
    base = SENSORS["os1-64"]
    variants = [randomized_sensor(base, np.random.default_rng(k)) for k in range(80)]
    falloffs = [v.range_falloff for v in variants if v.range_falloff]
    assert 0.45 < len(falloffs) / len(variants) < 0.75  # p = 0.6
    for start, scale in falloffs:
        assert variation.range_falloff_start[0] <= start <= variation.range_falloff_start[1]
        assert variation.range_falloff_scale[0] <= scale <= variation.range_falloff_scale[1]
    keyframes = [v for v in variants if v.min_range > base.min_range]
    assert 0.1 < len(keyframes) / len(variants) < 0.4  # p = 0.25
    # A keyframe keeps 20-50 % of the returns: dropout >= 0.5, and none within 1 m.
    assert all(v.dropout >= 0.5 and v.min_range >= 1.0 for v in keyframes)
    assert all(v.dropout <= variation.dropout[1] for v in variants if v not in keyframes)


def test_range_falloff_thins_the_far_field_only():
    base = SENSORS["os1-64"]
    steep = type(base)(**{**base.__dict__, "range_falloff": (8.0, 10.0)})
    np.testing.assert_allclose(steep.falloff_loss(np.array([0.0, 8.0, 18.0])), [0, 0, 1 - np.e**-1])

    def returns_by_range(sensor):
        scan = SimulatedDrive(SimulationSpec("urban", "os1-64", 2, 5), sensor=sensor).scan(0)
        ranges = np.linalg.norm(scan.points[:, :2], axis=1)
        return (ranges < 6.0).sum(), (ranges > 30.0).sum()

    (near, far), (steep_near, steep_far) = returns_by_range(base), returns_by_range(steep)
    assert far > 1000 and steep_far < 0.02 * far  # 1 - exp(-4.8) of them lost, at least
    assert abs(steep_near - near) < 0.05 * near  # the near field is untouched


def test_validation_worlds_keep_their_styles_when_training_gains_one():
    assert set(VALIDATION_STYLES) < set(STYLES) and "boulevard" not in VALIDATION_STYLES


def test_range_quantisation_and_dead_beams_reach_the_scan():
    base = SENSORS["os1-64"]
    dead = tuple(1.0 if b % 8 == 0 else 0.0 for b in range(base.num_beams))
    sensor = randomized_sensor(
        base,
        np.random.default_rng(0),
        SensorVariation(
            keep_every_other_beam=0.0,
            fov_scale=(1.0, 1.0),
            fov_shift_deg=(0.0, 0.0),
            range_resolutions=(0.05,),
            weak_beam_share=(0.0, 0.0),
            range_falloff_probability=0.0,
            keyframe_probability=0.0,
        ),
    )
    sensor = type(sensor)(**{**sensor.__dict__, "beam_dropout": dead, "mount_tilt_deg": (0.0, 0.0)})
    drive = SimulatedDrive(SimulationSpec("urban", "os1-64", 2, 5), sensor=sensor)
    scan = drive.scan(0)
    ranges = np.linalg.norm(scan.points.astype(np.float64), axis=1)
    assert np.abs(ranges / 0.05 - np.round(ranges / 0.05)).max() < 1e-3  # float32 rounding only
    assert not np.isin(scan.ring, np.arange(0, base.num_beams, 8)).any() and len(scan.ring) > 10_000


def test_frames_apart_takes_the_first_frame_far_enough():
    poses = np.stack([make_transform(np.eye(3), (x, 0.0, 0.0)) for x in np.arange(0.0, 30.0, 1.5)])
    for seed in range(5):
        i, j = frames_apart(poses, 10.0, np.random.default_rng(seed))
        gap = poses[j][0, 3] - poses[i][0, 3]
        assert 10.0 <= gap < 11.5
    # A drive shorter than the distance gives its two ends.
    assert frames_apart(poses, 100.0, np.random.default_rng(0)) == (0, len(poses) - 1)


def test_stream_pairs_are_deterministic_varied_and_correct():
    pairs = SyntheticPairs()
    first, again = pairs[7], pairs[7]
    np.testing.assert_array_equal(first.source, again.source)
    np.testing.assert_array_equal(first.transform, again.transform)
    drawn = [pairs[k] for k in range(6)]
    low, high = SyntheticPairConfig().distance_range
    assert all(low - 2.0 <= p.distance <= high + 2.0 for p in drawn)
    assert len({len(p.source) for p in drawn}) == len(drawn)
    near = min(drawn, key=lambda p: p.distance)
    assert _share_within(near) >= 0.4


def test_validation_set_covers_every_sensor_and_distance_once_per_world():
    pairs = validation_pairs(sensors=("hdl32", "os1-64"), distances=(10.0, 30.0))
    assert [p.sequence for p in pairs] == [
        "val-hdl32-0-10m",
        "val-hdl32-0-30m",
        "val-os1-64-1-10m",
        "val-os1-64-1-30m",
    ]
    assert all(abs(p.distance - d) < 2.0 for p, d in zip(pairs, (10, 30, 10, 30), strict=True))
    assert _share_within(pairs[0]) >= 0.4
    assert set(HELD_OUT_SENSORS).isdisjoint(TRAIN_SENSORS)


def test_product_recipe_round_trips_through_the_checkpoint_dict():
    config = get_train_config("compact", "product")
    assert config.synthetic == SyntheticPairConfig()
    assert TrainConfig.from_dict(config.to_dict()) == config
    assert TrainConfig.from_dict(get_train_config("compact").to_dict()).synthetic is None
    with pytest.raises(KeyError):
        get_train_config("compact", "nope")
