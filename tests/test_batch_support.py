"""Shared pieces of the batch / eval / view tests: a deterministic fake registrar, synthetic
KITTI-layout drives and manifests. Holds no tests itself.

The fake registers index-aligned clouds with a Kabsch fit (target row i ~= T @ source row i),
so on the synthetic drives below (every scan = the same world points seen from the frame's pose)
it recovers the ground truth exactly. It counts its encode calls; UGP_TEST_ENCODE_DELAY_S slows
each encode (for the kill-and-resume test, which runs `ugp batch` in a subprocess with
--registrar-factory test_batch_support:make_fake_registrar).
"""

from __future__ import annotations

import json
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ugp_core.data.kitti import KITTI_TR_VELO_TO_CAM, lidar_to_cam_poses, orthonormalized, write_calib, write_poses, write_scan
from ugp_core.geometry import apply_transform, inverse_transform, make_transform, rotation_about_z

TESTS_DIR = Path(__file__).resolve().parent
FACTORY = "test_batch_support:make_fake_registrar"
ENCODE_DELAY_ENV = "UGP_TEST_ENCODE_DELAY_S"
INLIER_RADIUS_M = 0.1


@dataclass(frozen=True)
class FakeEncoding:
    points: np.ndarray  # (N, 3) float32

    @property
    def nbytes(self) -> int:
        return int(self.points.nbytes)


@dataclass(frozen=True)
class FakeRegistration:
    transform: np.ndarray
    ok: bool
    confidence: float
    inliers: int
    num_correspondences: int
    timings_ms: dict[str, float]
    estimator: str
    correspondences: np.ndarray | None

    def to_dict(self) -> dict[str, Any]:
        return {"transform": self.transform.tolist(), "ok": self.ok, "confidence": self.confidence}


def kabsch(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(4, 4) float64 T minimising sum ||T @ source_i - target_i||^2; source, target (n, 3)."""
    src, tgt = source.astype(np.float64), target.astype(np.float64)
    src_mean, tgt_mean = src.mean(axis=0), tgt.mean(axis=0)
    u, _, vt = np.linalg.svd((src - src_mean).T @ (tgt - tgt_mean))
    sign = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    rotation = vt.T @ np.diag([1.0, 1.0, sign]) @ u.T
    return make_transform(rotation, tgt_mean - rotation @ src_mean)


class FakeRegistrar:
    """Registerer with Kabsch on index-aligned points; counts encodes (thread-safe)."""

    min_points = 16

    def __init__(self, encode_delay_s: float = 0.0) -> None:
        self.encode_delay_s = encode_delay_s
        self.metadata = {"name": "fake-kabsch", "version": "test"}
        self.encode_calls = 0
        self._lock = threading.Lock()

    def encode(self, points: np.ndarray) -> FakeEncoding:
        if len(points) < self.min_points:
            raise ValueError(f"too few points: {len(points)} < {self.min_points}")
        with self._lock:
            self.encode_calls += 1
        time.sleep(self.encode_delay_s)
        return FakeEncoding(np.asarray(points, np.float32).copy())

    def match(self, source: FakeEncoding, target: FakeEncoding, estimator: str = "lgr",
              return_correspondences: bool = False) -> FakeRegistration:
        count = min(len(source.points), len(target.points))
        src, tgt = source.points[:count], target.points[:count]
        transform = kabsch(src, tgt)
        residuals = np.linalg.norm(apply_transform(src.astype(np.float64), transform) - tgt, axis=1)
        inliers = int((residuals < INLIER_RADIUS_M).sum())
        return FakeRegistration(
            transform=transform, ok=inliers > count // 2, confidence=inliers / count, inliers=inliers,
            num_correspondences=count, timings_ms={"match": 0.01 * count}, estimator=estimator,
            correspondences=np.hstack([src, tgt]).astype(np.float32) if return_correspondences else None,
        )


def make_fake_registrar() -> FakeRegistrar:
    """The --registrar-factory entry point (subprocesses, Ray actors)."""
    return FakeRegistrar(encode_delay_s=float(os.environ.get(ENCODE_DELAY_ENV, "0")))


def synthetic_drive_poses(num_frames: int, step_m: float = 1.5, seed: int = 0) -> np.ndarray:
    """(F, 4, 4) lidar -> world poses: forward steps with a little yaw and lateral wander."""
    rng = np.random.default_rng(seed)
    poses, yaw, position = [], 0.0, np.zeros(3)
    for _ in range(num_frames):
        poses.append(make_transform(rotation_about_z(yaw), position.copy()))
        yaw += rng.uniform(-0.05, 0.05)
        position = position + step_m * np.array([np.cos(yaw), np.sin(yaw), 0.0]) + rng.normal(0, 0.02, 3)
    return np.stack(poses)


def write_synthetic_drive(root: Path, sequence: str = "00", num_frames: int = 31, num_points: int = 400,
                          seed: int = 0, sensor: str | None = None) -> np.ndarray:
    """A KITTI-layout drive whose every scan is the same world points in the frame's sensor
    frame (row i of every scan is world point i); `sensor` writes a dataset.json naming it.
    Returns the (F, 4, 4) lidar poses."""
    rng = np.random.default_rng(seed)
    world = np.column_stack([rng.uniform(-30, 80, num_points), rng.uniform(-30, 30, num_points),
                             rng.uniform(-2, 5, num_points)])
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
        write_scan(directory / "velodyne" / f"{index:06d}.bin", np.column_stack([scan, np.zeros(len(scan))]).astype(np.float32))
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
        (str(scans / f"{i:06d}.bin"), str(scans / f"{i + 1:06d}.bin"), inverse_transform(poses[i + 1]) @ poses[i])
        for i in range(len(poses) - 1)
    ]
    return write_manifest(path, pairs)
