"""KITTI odometry layout: one reader for real and simulated drives.

    ROOT/sequences/XX/velodyne/NNNNNN.bin   float32 x, y, z, intensity per point
    ROOT/sequences/XX/calib.txt             P0..P3 (3x4 camera matrices), Tr (3x4 velodyne -> cam0)
    ROOT/poses/XX.txt                       one 3x4 cam0 pose per frame, 12 floats row-major

KITTI's poses map cam0 of frame i into cam0 of frame 0. The lidar pose of frame i in the velodyne
frame of frame 0 is  inv(Tr) @ P_i @ Tr  (the GeoTransformer/FCGF convention), so the relative
transform between two scans is  inv(lidar_pose_j) @ lidar_pose_i.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ugp_core.geometry.se3 import inverse_transform
from ugp_core.io import read_points, write_points

# Calibration of KITTI odometry sequence 00 (rotation re-orthonormalised): used for simulated
# sequences so that they exercise the same cam0 <-> velodyne conversion as real ones.
KITTI_TR_VELO_TO_CAM = np.array(
    [
        [4.276802385584e-04, -9.999672484946e-01, -8.084491683471e-03, -1.198459927713e-02],
        [-7.210626507497e-03, 8.081198471645e-03, -9.999413164504e-01, -5.403984729748e-02],
        [9.999738645903e-01, 4.859485810390e-04, -7.206933692422e-03, -2.921968648686e-01],
    ]
)
KITTI_P0 = np.array(
    [[718.856, 0.0, 607.1928, 0.0], [0.0, 718.856, 185.2157, 0.0], [0.0, 0.0, 1.0, 0.0]]
)
KITTI_STEREO_BASELINE_PX = -386.1448  # P1[0, 3] = -fx * baseline


def _homogeneous(matrix_3x4: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :4] = matrix_3x4
    return out


def orthonormalized(transform: np.ndarray) -> np.ndarray:
    """(4, 4) with its rotation block projected onto SO(3) (SVD); translation kept."""
    u, _, vt = np.linalg.svd(transform[:3, :3])
    out = np.array(transform, np.float64, copy=True)
    out[:3, :3] = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    return out


def read_calib(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """calib.txt -> {"P0": (3, 4), ..., "Tr": (4, 4) float64 velodyne -> cam0}."""
    calib: dict[str, np.ndarray] = {}
    for line in Path(path).read_text().splitlines():
        if ":" not in line:
            continue
        key, values = line.split(":", 1)
        numbers = np.array(values.split(), np.float64)
        if numbers.size != 12:
            raise ValueError(f"{path}: entry {key!r} has {numbers.size} numbers, expected 12 (3x4)")
        calib[key.strip()] = numbers.reshape(3, 4)
    if "Tr" not in calib:
        raise ValueError(f"{path}: no 'Tr' (velodyne -> cam0) entry")
    calib["Tr"] = _homogeneous(calib["Tr"])
    return calib


def read_poses(path: str | os.PathLike) -> np.ndarray:
    """poses/XX.txt -> (F, 4, 4) float64 cam0 poses."""
    values = np.loadtxt(path, dtype=np.float64, ndmin=2)
    if values.shape[1] != 12:
        raise ValueError(f"{path}: {values.shape[1]} numbers a line, expected 12 (3x4 row-major)")
    poses = np.tile(np.eye(4), (len(values), 1, 1))
    poses[:, :3, :4] = values.reshape(-1, 3, 4)
    return poses


def write_calib(path: str | os.PathLike, tr_velo_to_cam: np.ndarray) -> None:
    """Write calib.txt with KITTI-like P0..P3 and the given (3, 4) or (4, 4) Tr."""
    rows = {}
    for index in range(4):
        projection = KITTI_P0.copy()
        projection[0, 3] = KITTI_STEREO_BASELINE_PX * (index % 2)
        rows[f"P{index}"] = projection
    rows["Tr"] = np.asarray(tr_velo_to_cam)[:3, :4]
    Path(path).write_text(
        "".join(f"{key}: {' '.join(f'{v:.12e}' for v in m.ravel())}\n" for key, m in rows.items())
    )


def write_poses(path: str | os.PathLike, cam_poses: np.ndarray) -> None:
    """(F, 4, 4) cam0 poses -> poses/XX.txt."""
    np.savetxt(path, np.asarray(cam_poses)[:, :3, :4].reshape(-1, 12), fmt="%.12e")


def lidar_to_cam_poses(lidar_poses: np.ndarray, tr_velo_to_cam: np.ndarray) -> np.ndarray:
    """(F, 4, 4) lidar poses (any world frame) -> KITTI cam0 poses relative to frame 0."""
    relative = inverse_transform(lidar_poses[0]) @ lidar_poses
    return tr_velo_to_cam @ relative @ inverse_transform(tr_velo_to_cam)


class KittiSequence:
    """One sequence of a KITTI-layout folder (real KITTI odometry or `ugp simulate` output)."""

    def __init__(self, root: str | os.PathLike, sequence: str) -> None:
        self.root = Path(root)
        self.sequence = f"{int(sequence):02d}" if str(sequence).isdigit() else str(sequence)
        self.directory = self.root / "sequences" / self.sequence
        self.calib = read_calib(self.directory / "calib.txt")
        poses_path = self.root / "poses" / f"{self.sequence}.txt"
        if not poses_path.exists():
            raise FileNotFoundError(
                f"{poses_path}: no ground-truth poses (KITTI provides them for sequences 00-10 "
                "only)"
            )
        self._cam_poses = read_poses(poses_path)
        self._scans = sorted((self.directory / "velodyne").glob("*.bin"))
        if len(self._scans) != len(self._cam_poses):
            raise ValueError(
                f"{self.directory}: {len(self._scans)} scans but {len(self._cam_poses)} poses"
            )

    @property
    def name(self) -> str:
        return self.sequence

    @property
    def num_frames(self) -> int:
        return len(self._cam_poses)

    def lidar_poses(self) -> np.ndarray:
        """(F, 4, 4) float64 velodyne -> world (the velodyne frame of frame 0)."""
        tr = orthonormalized(self.calib["Tr"])
        return inverse_transform(tr) @ self._cam_poses @ tr

    def read_scan(self, index: int) -> np.ndarray:
        """(N, 3) float32 points of frame `index` in its velodyne frame."""
        return read_points(self._scans[index], "bin")


def write_scan(path: str | os.PathLike, xyzi: np.ndarray) -> None:
    """Write one (N, 4) float32 scan as a KITTI .bin."""
    write_points(path, xyzi, "bin")
