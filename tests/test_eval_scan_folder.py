"""A user's drive as a scan folder (scans in any format + poses.txt) and the ICP check of its
poses."""

from __future__ import annotations

import numpy as np
import pytest

from export.sample_clouds import synthetic_scan_sample
from helpers.fake_registrar import FACTORY, FakeRegistrar
from ugp_core.cli import main
from ugp_core.data import RegistrationPair
from ugp_core.data.pairs import PairDataset
from ugp_core.data.scan_folder import ScanFolderSequence, read_pose_rows
from ugp_core.evaluation.datasets import open_test_data
from ugp_core.evaluation.pose_check import (
    check_ground_truth,
    evaluated_items,
    evaluated_pairs,
    usable_items,
)
from ugp_core.evaluation.protocols import PROTOCOLS
from ugp_core.evaluation.runner import EvaluationConfig, ProtocolEvaluation
from ugp_core.geometry.se3 import (
    apply_transform,
    inverse_transform,
    make_transform,
    rotation_about_z,
)
from ugp_core.io import write_points

pytestmark = pytest.mark.torch

NUM_FRAMES = 24
STEP_M = 1.5
BAD_FRAME = 12


@pytest.fixture(scope="module")
def world() -> np.ndarray:
    """(N, 3) float32 structured scene (ground, cars, buildings, poles, trees) in world frame."""
    return synthetic_scan_sample(7, 240)


def _poses() -> np.ndarray:
    return np.stack(
        [
            make_transform(rotation_about_z(0.01 * k), (STEP_M * k, 0.2 * np.sin(k), 0.0))
            for k in range(NUM_FRAMES)
        ]
    )


def write_scan_folder(root, world, poses, recorded=None, formats=("pcd", "npy", "ply")):
    """Scans of `world` seen from `poses`, in rotating formats; poses.txt holds `recorded`
    (default: the true poses) as 3x4 rows."""
    (root / "scans").mkdir(parents=True)
    for k, pose in enumerate(poses):
        scan = apply_transform(world, inverse_transform(pose)).astype(np.float32)
        write_points(root / "scans" / f"{k:06d}.{formats[k % len(formats)]}", scan)
    rows = (poses if recorded is None else recorded)[:, :3, :].reshape(len(poses), 12)
    np.savetxt(root / "poses.txt", rows)
    (root / "sensor.txt").write_text("test-lidar\n")
    return root


def test_pose_rows_of_12_or_16_numbers(tmp_path):
    poses = _poses()[:3]
    np.savetxt(tmp_path / "a.txt", poses[:, :3, :].reshape(3, 12))
    np.savetxt(tmp_path / "b.txt", poses.reshape(3, 16))
    np.testing.assert_allclose(read_pose_rows(tmp_path / "a.txt"), poses, atol=1e-12)
    np.testing.assert_allclose(read_pose_rows(tmp_path / "b.txt"), poses, atol=1e-12)
    (tmp_path / "c.txt").write_text("1 2 3\n")
    with pytest.raises(ValueError, match="12 \\(3x4\\) or 16"):
        read_pose_rows(tmp_path / "c.txt")


def test_scan_folder_reads_every_format_and_refuses_a_count_mismatch(tmp_path, world):
    root = write_scan_folder(tmp_path / "drive", world, _poses())
    sequence = ScanFolderSequence(root)
    assert (sequence.num_frames, sequence.sensor, sequence.name) == (
        NUM_FRAMES,
        "test-lidar",
        "drive",
    )
    back = apply_transform(sequence.read_scan(4), sequence.lidar_poses()[4])
    np.testing.assert_allclose(back, world, atol=1e-3)
    (root / "scans" / "000000.pcd").unlink()
    with pytest.raises(ValueError, match="23 scans .* but 24 poses"):
        ScanFolderSequence(root)


def test_icp_check_keeps_a_right_ground_truth_and_flags_a_wrong_one(world):
    pose = make_transform(rotation_about_z(0.3), (8.0, 1.0, 0.1))
    source = world[::2]
    target = apply_transform(world[1::2], pose).astype(np.float32)
    right = check_ground_truth(RegistrationPair(source, target, pose, "s", 0, 1, 8.0))
    assert right.consistent() and right.rotation_deg < 0.2 and right.translation_m < 0.1
    off = make_transform(rotation_about_z(np.radians(2.0)), (0.5, 0.0, 0.0)) @ pose
    wrong = check_ground_truth(RegistrationPair(source, target, off, "s", 0, 1, 8.0))
    assert not wrong.consistent()


def test_evaluation_leaves_out_pairs_with_a_wrong_pose(tmp_path, world, capsys):
    poses = _poses()
    recorded = poses.copy()
    recorded[BAD_FRAME] = (
        make_transform(rotation_about_z(np.radians(3.0)), (0.0, 1.0, 0.0)) @ poses[BAD_FRAME]
    )
    root = write_scan_folder(tmp_path / "drive", world, poses, recorded)
    found = open_test_data(root)
    assert list(found) == ["test-lidar"]
    evaluation = ProtocolEvaluation(
        FakeRegistrar(), PROTOCOLS["cross-distance"], found, EvaluationConfig(distances=(4.0,))
    )
    records = evaluation.run(tmp_path / "pairs.jsonl", progress=False)
    used = {(r["source_index"], r["target_index"]) for r in records}
    assert used and all(BAD_FRAME not in pair for pair in used)
    assert evaluation.dropped_pairs[4.0] >= 1
    assert len(used) + evaluation.dropped_pairs[4.0] == len(
        {(i, j) for i, j in _walk(recorded, 4.0)}
    )
    # The CLI says how many it left out.
    assert (
        main(
            [
                "eval",
                "--data",
                str(root),
                "--protocol",
                "cross-distance",
                "--distances",
                "4",
                "--registrar-factory",
                FACTORY,
                "--out",
                str(tmp_path / "cli"),
                "--no-progress",
            ]
        )
        == 0
    )
    assert "left out: their ground truth failed the ICP pose check" in capsys.readouterr().out
    # The benchmarks take the same pairs (evaluated_items), and count the same ones out.
    (data,) = found.values()
    dataset = PairDataset(data.sequences, 4.0)
    items, dropped = evaluated_items(dataset, None)
    assert {dataset.index[k][1:] for k in items} == used
    assert dropped == evaluation.dropped_pairs[4.0]
    assert items == usable_items(dataset)
    assert evaluated_items(dataset, 2)[0] == [items[0], items[-1]]  # evenly spaced, ends kept
    jobs, dropped_by_distance = evaluated_pairs(data.sequences, [4.0], None)
    assert [item for _, _, item in jobs] == items and dropped_by_distance == {4.0: dropped}
    assert {distance for distance, _, _ in jobs} == {4.0}


def _walk(poses, distance):
    from ugp_core.data import make_pair_indices

    return make_pair_indices(poses, distance)
