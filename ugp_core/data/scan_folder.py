"""A user's own drive: a folder of scans in any format `ugp_core.io` reads plus a poses file.

Layout (what `ugp eval --data FOLDER` accepts besides KITTI and nuScenes):

    FOLDER/poses.txt     one pose a line, sensor -> world: 12 numbers (KITTI 3x4, row-major) or
                         16 (a 4x4 matrix, row-major); SLAM or GNSS/INS output
    FOLDER/scans/*       one scan per pose, in file-name order (.bin .npy .pcd .ply .las .laz);
                         scans directly in FOLDER work too
    FOLDER/sensor.txt    optional: the sensor's name for the tables (default: the folder's name)

Such poses are estimates, so `poses_are_estimates` is set and the evaluation checks each pair's
ground truth with ICP before using it (ugp_core.evaluation.pose_check).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ugp_core.io import SUPPORTED_FORMATS, read_points

POSES_FILE = "poses.txt"
SCANS_DIR = "scans"
SENSOR_FILE = "sensor.txt"


def read_pose_rows(path: str | os.PathLike) -> np.ndarray:
    """(F, 4, 4) float64 poses from a file of 12- or 16-number rows (blank lines ignored)."""
    rows = [line.split() for line in Path(path).read_text().splitlines() if line.strip()]
    widths = {len(row) for row in rows}
    if not rows or len(widths) != 1 or widths.pop() not in (12, 16):
        raise ValueError(f"{path}: every line must hold 12 (3x4) or 16 (4x4) numbers")
    try:
        values = np.asarray(rows, np.float64)
    except ValueError as exc:
        raise ValueError(f"{path}: not numbers ({exc})") from None
    poses = np.tile(np.eye(4), (len(values), 1, 1))
    poses[:, :3, :] = values.reshape(len(values), -1, 4)[:, :3, :]
    if not np.all(np.isfinite(poses)):
        raise ValueError(f"{path}: non-finite pose values")
    return poses


def is_scan_folder(path: Path) -> bool:
    return (path / POSES_FILE).is_file()


class ScanFolderSequence:
    """One drive in the layout above (a LidarSequence for PairDataset and the evaluation)."""

    poses_are_estimates = True

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)
        if not is_scan_folder(self.root):
            raise FileNotFoundError(f"{self.root}: no {POSES_FILE}")
        self._poses = read_pose_rows(self.root / POSES_FILE)
        scan_dir = self.root / SCANS_DIR if (self.root / SCANS_DIR).is_dir() else self.root
        suffixes = {f".{name}" for name in SUPPORTED_FORMATS}
        self.scan_paths = sorted(
            p for p in scan_dir.iterdir() if p.suffix.lower() in suffixes and p.is_file()
        )
        if len(self.scan_paths) != len(self._poses):
            raise ValueError(
                f"{self.root}: {len(self.scan_paths)} scans in {scan_dir} but "
                f"{len(self._poses)} poses in {POSES_FILE}"
            )
        sensor_file = self.root / SENSOR_FILE
        self.sensor = sensor_file.read_text().strip() if sensor_file.is_file() else self.root.name

    @property
    def name(self) -> str:
        return self.root.name

    @property
    def num_frames(self) -> int:
        return len(self._poses)

    def lidar_poses(self) -> np.ndarray:
        """(F, 4, 4) float64 sensor -> world."""
        return self._poses.copy()

    def read_scan(self, index: int) -> np.ndarray:
        """(N, 3) float32 points of frame `index` in its sensor frame."""
        return read_points(self.scan_paths[index])
