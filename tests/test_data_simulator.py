"""Simulator: KITTI round trip, ground-truth overlap, beam geometry, point counts, determinism."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from helpers.ci_guard import require_module

require_module("open3d")

from ugp_core.cli import main as ugp_main  # noqa: E402
from ugp_core.data import SENSORS, KittiSequence, PairDataset  # noqa: E402
from ugp_core.data.sequence import SimulatedDrive, SimulationSpec, write_kitti_sequence  # noqa: E402
from ugp_core.geometry.se3 import apply_transform, inverse_transform, rotation_about_z  # noqa: E402

# Every test simulates scans or whole sequences (seconds each on 2 cores).
pytestmark = pytest.mark.slow

SPEC = SimulationSpec(style="urban", sensor="hdl64", num_frames=14, seed=3)
# Real sensors' scan sizes (KITTI HDL-64E ~120k, nuScenes HDL-32E ~35k, VLP-16 20-30k in town).
POINT_COUNT_RANGES = {
    "hdl64": (100_000, 130_000),
    "hdl32": (28_000, 42_000),
    "vlp16": (15_000, 35_000),
}


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    root = tmp_path_factory.mktemp("sim")
    write_kitti_sequence(root, "00", SPEC, progress=False)
    return root, SimulatedDrive(SPEC)


def test_simulated_sequence_loads_through_kitti_reader(simulated):
    root, drive = simulated
    sequence = KittiSequence(root, "00")
    assert sequence.num_frames == SPEC.num_frames
    # The reader converts the cam0 poses back to lidar poses relative to frame 0.
    expected = inverse_transform(drive.poses[0]) @ drive.poses
    np.testing.assert_allclose(sequence.lidar_poses(), expected, atol=1e-6)
    scan = sequence.read_scan(5)
    np.testing.assert_array_equal(scan, drive.scan(5).points)
    assert scan.dtype == np.float32 and scan.shape[1] == 3


def test_ten_metre_pair_overlaps_under_ground_truth(simulated):
    root, _ = simulated
    pairs = PairDataset([KittiSequence(root, "00")], distance=10.0)
    assert len(pairs) >= 1
    pair = pairs[0]
    assert pair.distance >= 10.0
    tree = cKDTree(pair.target)

    def share_within(transform: np.ndarray, points: np.ndarray) -> float:
        distances, _ = tree.query(apply_transform(points, transform), distance_upper_bound=0.3)
        return float(np.mean(distances < 0.3))

    assert share_within(pair.transform, pair.source) >= 0.5
    # Off the ground (which matches itself under almost any yaw), structure must align too, and a
    # 3 degree yaw error must visibly break it, or the overlap above proves little.
    structure = pair.source[pair.source[:, 2] > -1.0]
    wrong = pair.transform.copy()
    wrong[:3, :3] = rotation_about_z(np.deg2rad(3.0)) @ wrong[:3, :3]
    assert share_within(pair.transform, structure) >= 0.5
    assert share_within(wrong, structure) < 0.6 * share_within(pair.transform, structure)


def test_recovered_beam_elevations_match_the_sensor_model(simulated):
    _, drive = simulated
    points = drive.scan(7).points.astype(np.float64)
    elevation = np.degrees(np.arctan2(points[:, 2], np.linalg.norm(points[:, :2], axis=1)))
    # Recover the beams from the points alone: clusters of elevation 0.05 deg wide.
    recovered, counts = np.unique(np.round(elevation, 2), return_counts=True)
    recovered = recovered[counts >= 50]
    model = np.asarray(SENSORS["hdl64"].elevations_deg)
    assert np.abs(recovered[:, None] - model[None]).min(axis=1).max() < 0.01
    below_horizon = model[model < -1.0]  # the top beams may see only sky
    assert np.abs(below_horizon[:, None] - recovered[None]).min(axis=1).max() < 0.01


@pytest.mark.parametrize("sensor", sorted(POINT_COUNT_RANGES))
@pytest.mark.parametrize("style", ["urban", "rural"])
def test_point_counts_match_the_real_sensor(sensor, style):
    drive = SimulatedDrive(SimulationSpec(style=style, sensor=sensor, num_frames=3, seed=21))
    low, high = POINT_COUNT_RANGES[sensor]
    assert low <= len(drive.scan(1).points) <= high


def test_same_seed_gives_the_same_scan_and_another_seed_does_not():
    spec = SimulationSpec(style="suburban", sensor="vlp16", num_frames=4, seed=5)
    first, second = SimulatedDrive(spec), SimulatedDrive(spec)
    np.testing.assert_array_equal(first.scan(2).xyzi(), second.scan(2).xyzi())
    other = SimulatedDrive(SimulationSpec(style="suburban", sensor="vlp16", num_frames=4, seed=6))
    assert other.scan(2).points.shape != first.scan(2).points.shape or not np.array_equal(
        other.scan(2).points, first.scan(2).points
    )


def test_simulate_command_writes_a_readable_sequence(tmp_path):
    code = ugp_main(
        [
            "simulate",
            str(tmp_path),
            "--sensor",
            "vlp16",
            "--style",
            "rural",
            "--frames",
            "3",
            "--seed",
            "2",
            "--sequence",
            "04",
        ]
    )
    assert code == 0
    sequence = KittiSequence(tmp_path, "04")
    assert sequence.num_frames == 3
    steps = np.linalg.norm(np.diff(sequence.lidar_poses()[:, :3, 3], axis=0), axis=1)
    assert np.all((steps > 0.8) & (steps < 2.2))  # 10 Hz at town and country speeds
    assert ugp_main(["simulate", str(tmp_path), "--style", "moon"]) == 2


def test_dataset_builder_writes_splits_and_resumes(tmp_path):
    from ugp_core.data import read_splits, split_sequences
    from ugp_core.data.dataset_builder import generate_dataset
    from ugp_core.data.splits import DatasetPreset, SequencePlan

    preset = DatasetPreset(
        "tiny",
        (
            SequencePlan("00", "train", "rural", 100_000, 2),
            SequencePlan("01", "val", "urban", 200_000, 2),
            SequencePlan("02", "test", "suburban", 300_000, 2),
        ),
    )
    root = generate_dataset(tmp_path, preset, ("vlp16",), progress=False)["vlp16"]
    assert read_splits(root) == {"train": ["00"], "val": ["01"], "test": ["02"]}
    assert [s.num_frames for s in split_sequences(root, "test")] == [2]
    scan = root / "sequences" / "02" / "velodyne" / "000001.bin"
    stamp = scan.stat().st_mtime_ns
    generate_dataset(tmp_path, preset, ("vlp16",), progress=False)
    assert scan.stat().st_mtime_ns == stamp  # complete sequences are not simulated again


def test_dataset_of_chosen_splits_lists_only_the_complete_ones(tmp_path):
    from ugp_core.data.dataset_builder import generate_dataset
    from ugp_core.data.splits import PRESETS, read_splits

    preset = PRESETS["small"]
    roots = generate_dataset(tmp_path, preset, ("vlp16",), progress=False, splits=("test",))
    root = roots["vlp16"]
    assert read_splits(root) == {"test": preset.split("test")}
    assert sorted(p.name for p in (root / "sequences").iterdir()) == preset.split("test")
    with pytest.raises(ValueError, match="unknown splits"):
        generate_dataset(tmp_path, preset, ("vlp16",), progress=False, splits=("dev",))
