"""Shared pieces of the batch / eval / view tests: synthetic KITTI-layout drives and manifests.
Holds no tests itself; the fake registrar they run is tests/helpers/fake_registrar.py.

On these drives every scan is the same world points seen from the frame's pose (row i of every
scan is world point i), so the fake's index-aligned Kabsch fit recovers the ground truth exactly.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ugp_core.data.kitti import (
    KITTI_TR_VELO_TO_CAM,
    lidar_to_cam_poses,
    orthonormalized,
    write_calib,
    write_poses,
    write_scan,
)
from ugp_core.geometry import apply_transform, inverse_transform, make_transform, rotation_about_z


def synthetic_drive_poses(num_frames: int, step_m: float = 1.5, seed: int = 0) -> np.ndarray:
    """(F, 4, 4) lidar -> world poses: forward steps with a little yaw and lateral wander."""
    rng = np.random.default_rng(seed)
    poses, yaw, position = [], 0.0, np.zeros(3)
    for _ in range(num_frames):
        poses.append(make_transform(rotation_about_z(yaw), position.copy()))
        yaw += rng.uniform(-0.05, 0.05)
        position = (
            position + step_m * np.array([np.cos(yaw), np.sin(yaw), 0.0]) + rng.normal(0, 0.02, 3)
        )
    return np.stack(poses)


def write_synthetic_drive(
    root: Path,
    sequence: str = "00",
    num_frames: int = 31,
    num_points: int = 400,
    seed: int = 0,
    sensor: str | None = None,
) -> np.ndarray:
    """A KITTI-layout drive whose every scan is the same world points in the frame's sensor
    frame (row i of every scan is world point i); `sensor` writes a dataset.json naming it.
    Returns the (F, 4, 4) lidar poses."""
    rng = np.random.default_rng(seed)
    world = np.column_stack(
        [
            rng.uniform(-30, 80, num_points),
            rng.uniform(-30, 30, num_points),
            rng.uniform(-2, 5, num_points),
        ]
    )
    poses = synthetic_drive_poses(num_frames, seed=seed)
    directory = root / "sequences" / sequence
    (directory / "velodyne").mkdir(parents=True, exist_ok=True)
    (root / "poses").mkdir(parents=True, exist_ok=True)
    tr = orthonormalized(np.vstack([KITTI_TR_VELO_TO_CAM, [0.0, 0.0, 0.0, 1.0]]))
    write_calib(directory / "calib.txt", tr)
    write_poses(root / "poses" / f"{sequence}.txt", lidar_to_cam_poses(poses, tr))
    if sensor is not None:
        (root / "dataset.json").write_text(json.dumps({"sensor": sensor}))
    for index, pose in enumerate(poses):
        scan = apply_transform(world, inverse_transform(pose)).astype(np.float32)
        write_scan(
            directory / "velodyne" / f"{index:06d}.bin",
            np.column_stack([scan, np.zeros(len(scan))]).astype(np.float32),
        )
    return poses


def write_manifest(path: Path, pairs: list[tuple[str, str, np.ndarray | None]]) -> Path:
    """A JSONL manifest of (source, target, transform or None) with paths as given."""
    with open(path, "w") as handle:
        for source, target, transform in pairs:
            row: dict[str, Any] = {"source": source, "target": target}
            if transform is not None:
                row["transform"] = np.asarray(transform).tolist()
            handle.write(json.dumps(row) + "\n")
    return path


def chain_manifest(root: Path, poses: np.ndarray, path: Path, sequence: str = "00") -> Path:
    """Manifest of the consecutive pairs (i, i+1) of a synthetic drive, with ground truth."""
    scans = root / "sequences" / sequence / "velodyne"
    pairs = [
        (
            str(scans / f"{i:06d}.bin"),
            str(scans / f"{i + 1:06d}.bin"),
            inverse_transform(poses[i + 1]) @ poses[i],
        )
        for i in range(len(poses) - 1)
    ]
    return write_manifest(path, pairs)
