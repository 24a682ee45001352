"""nuScenes v1.0 reader (JSON tables only, no devkit): LIDAR_TOP scans and poses per scene.

    ROOT/VERSION/{scene,sample,sample_data,ego_pose,calibrated_sensor,sensor}.json
    ROOT/samples/LIDAR_TOP/*.pcd.bin    float32 x, y, z, intensity, ring per point
    ROOT/sweeps/LIDAR_TOP/*.pcd.bin     (non-key frames)

The lidar pose of a sample_data record is  ego_pose (ego -> global) @ calibrated_sensor
(sensor -> ego), both given as translation + quaternion (w, x, y, z). A NuScenesSequence has the
same interface as KittiSequence, so PairDataset builds the same RegistrationPairs from it.
Official trainval splits need the devkit's scene lists: pass scene names explicitly; the mini
split is included below.
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ugp_core.io import PointCloudFormatError

NUSCENES_VALUES_PER_POINT = 5
LIDAR_CHANNEL = "LIDAR_TOP"
TABLES = ("scene", "sample", "sample_data", "ego_pose", "calibrated_sensor", "sensor")
NUSCENES_MINI_SPLITS = {
    "mini_train": (
        "scene-0061",
        "scene-0553",
        "scene-0655",
        "scene-0757",
        "scene-0796",
        "scene-1077",
        "scene-1094",
        "scene-1100",
    ),
    "mini_val": ("scene-0103", "scene-0916"),
}


def quaternion_to_rotation(quaternion: list[float] | np.ndarray) -> np.ndarray:
    """(w, x, y, z) -> (3, 3) float64 (normalised first)."""
    w, x, y, z = np.asarray(quaternion, np.float64) / np.linalg.norm(quaternion)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _pose(record: dict) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, :3] = quaternion_to_rotation(record["rotation"])
    transform[:3, 3] = record["translation"]
    return transform


def read_nuscenes_scan(path: str | os.PathLike) -> np.ndarray:
    """(N, 3) float32 x, y, z of a .pcd.bin (5 float32 values a point)."""
    data = np.fromfile(path, dtype="<f4")
    if data.size == 0 or data.size % NUSCENES_VALUES_PER_POINT:
        raise PointCloudFormatError.build(
            os.fspath(path),
            f"{data.size} float32 values, not a positive multiple of 5",
            "nuScenes .pcd.bin records of float32 x, y, z, intensity, ring",
        )
    points = np.ascontiguousarray(data.reshape(-1, NUSCENES_VALUES_PER_POINT)[:, :3])
    if not np.isfinite(points).all():
        raise PointCloudFormatError.build(os.fspath(path), "NaN/inf coordinates", "finite x, y, z")
    return points


class NuScenesTables:
    """The JSON tables of one nuScenes version, indexed by token."""

    def __init__(self, root: str | os.PathLike, version: str = "v1.0-trainval") -> None:
        self.root = Path(root)
        self.version = version
        tables = {}
        for table in TABLES:
            path = self.root / version / f"{table}.json"
            if not path.exists():
                raise FileNotFoundError(
                    f"{path}: nuScenes table missing (is ROOT/{version}/ right?)"
                )
            tables[table] = {record["token"]: record for record in json.loads(path.read_text())}
        self.scenes = {record["name"]: record for record in tables["scene"].values()}
        self.samples = tables["sample"]
        self.ego_poses = tables["ego_pose"]
        self.calibrated_sensors = tables["calibrated_sensor"]
        self.sensors = tables["sensor"]
        self._lidar_by_scene: dict[str, list[dict]] = defaultdict(list)
        for record in tables["sample_data"].values():
            calibration = self.calibrated_sensors[record["calibrated_sensor_token"]]
            if self.sensors[calibration["sensor_token"]]["channel"] != LIDAR_CHANNEL:
                continue
            scene_token = self.samples[record["sample_token"]]["scene_token"]
            self._lidar_by_scene[scene_token].append(record)

    def lidar_records(self, scene_name: str, keyframes_only: bool = True) -> list[dict]:
        """LIDAR_TOP sample_data records of a scene in time order."""
        if scene_name not in self.scenes:
            raise KeyError(f"scene {scene_name!r} not in {self.root / self.version}")
        records = self._lidar_by_scene[self.scenes[scene_name]["token"]]
        if keyframes_only:
            records = [r for r in records if r["is_key_frame"]]
        return sorted(records, key=lambda r: r["timestamp"])


class NuScenesSequence:
    """One scene's LIDAR_TOP scans (key frames by default, 2 Hz; all sweeps 20 Hz)."""

    def __init__(
        self, tables: NuScenesTables, scene_name: str, keyframes_only: bool = True
    ) -> None:
        self.tables = tables
        self.scene_name = scene_name
        self.records = tables.lidar_records(scene_name, keyframes_only)

    @property
    def name(self) -> str:
        return self.scene_name

    @property
    def num_frames(self) -> int:
        return len(self.records)

    def lidar_poses(self) -> np.ndarray:
        """(F, 4, 4) float64 sensor -> global."""
        return (
            np.stack(
                [
                    _pose(self.tables.ego_poses[r["ego_pose_token"]])
                    @ _pose(self.tables.calibrated_sensors[r["calibrated_sensor_token"]])
                    for r in self.records
                ]
            )
            if self.records
            else np.zeros((0, 4, 4))
        )

    def read_scan(self, index: int) -> np.ndarray:
        """(N, 3) float32 points of frame `index` in the lidar frame."""
        return read_nuscenes_scan(self.tables.root / self.records[index]["filename"])


def nuscenes_sequences(
    root: str | os.PathLike,
    version: str = "v1.0-trainval",
    scenes: Sequence[str] | None = None,
    keyframes_only: bool = True,
) -> list[NuScenesSequence]:
    """Sequences for the given scene names (default: every scene of the version, by name)."""
    tables = NuScenesTables(root, version)
    names = sorted(tables.scenes) if scenes is None else list(scenes)
    return [NuScenesSequence(tables, name, keyframes_only) for name in names]
