"""Simulated drives: world + trajectory + sensor, written in the KITTI odometry layout.

Random streams are keyed by (seed, purpose[, frame]) so a frame's scan depends only on the seed
and its index: the same seed gives the same world, drive and scans, in any order, on any machine.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ugp_core.data.kitti import (
    KITTI_TR_VELO_TO_CAM,
    lidar_to_cam_poses,
    orthonormalized,
    write_calib,
    write_poses,
    write_scan,
)
from ugp_core.data.raycast import LidarSimulator, Scan
from ugp_core.data.sensors import SensorModel, get_sensor
from ugp_core.data.trajectory import DriveConfig, drive_poses, drive_stations, speed_profile
from ugp_core.data.world import World, generate_world, resolve_style
from ugp_core.geometry.se3 import transform_from_euler

_DRIVE_STREAM = 1
_SCAN_STREAM = 2


@dataclass(frozen=True)
class SimulationSpec:
    style: str = "urban"
    sensor: str = "hdl64"
    num_frames: int = 100
    seed: int = 0
    drive: DriveConfig = field(default_factory=DriveConfig)


class SimulatedDrive:
    """A planned drive: `poses` (F, 4, 4) float64 lidar -> world, `times` (F,) float64 seconds."""

    def __init__(self, spec: SimulationSpec, sensor: SensorModel | None = None) -> None:
        """sensor: a model to use instead of the named `spec.sensor` (a randomised variant)."""
        self.spec = spec
        self.sensor: SensorModel = sensor if sensor is not None else get_sensor(spec.sensor)
        style = resolve_style(spec.style)
        rng = np.random.default_rng([spec.seed, _DRIVE_STREAM])
        speeds = speed_profile(rng, style.drive_speed, spec.num_frames, spec.drive)
        stations = drive_stations(speeds, spec.drive)
        self.world: World = generate_world(style, spec.seed, float(stations[-1]))
        mount = transform_from_euler(*np.deg2rad(self.sensor.mount_tilt_deg), 0.0)
        self.poses = (
            drive_poses(self.world, stations, self.sensor.mount_height, rng, spec.drive) @ mount
        )
        self.times = np.arange(spec.num_frames) / spec.drive.frame_rate_hz
        self._simulator: LidarSimulator | None = None

    @property
    def num_frames(self) -> int:
        return self.spec.num_frames

    def scan(self, index: int) -> Scan:
        """The scan of frame `index` in its sensor frame."""
        if self._simulator is None:
            self._simulator = LidarSimulator(self.world, self.sensor)
        rng = np.random.default_rng([self.spec.seed, _SCAN_STREAM, index])
        return self._simulator.scan(self.poses[index], float(self.times[index]), rng)


def write_kitti_sequence(
    root: str | os.PathLike, sequence: str, spec: SimulationSpec, progress: bool = True
) -> Path:
    """Simulate a drive into ROOT/sequences/XX (velodyne/, calib.txt, times.txt,
    simulation.json) and ROOT/poses/XX.txt, replacing an earlier one. Returns the directory."""
    root = Path(root)
    directory = root / "sequences" / sequence
    (directory / "velodyne").mkdir(parents=True, exist_ok=True)
    (root / "poses").mkdir(parents=True, exist_ok=True)
    for stale in (directory / "velodyne").glob("*.bin"):
        stale.unlink()
    drive = SimulatedDrive(spec)
    tr = orthonormalized(np.vstack([KITTI_TR_VELO_TO_CAM, [0.0, 0.0, 0.0, 1.0]]))
    write_calib(directory / "calib.txt", tr)
    write_poses(root / "poses" / f"{sequence}.txt", lidar_to_cam_poses(drive.poses, tr))
    np.savetxt(directory / "times.txt", drive.times, fmt="%.6e")
    frames = tqdm(
        range(spec.num_frames),
        desc=f"simulate {sequence} ({spec.style}, {spec.sensor})",
        unit="scan",
        disable=not progress,
    )
    for index in frames:
        write_scan(directory / "velodyne" / f"{index:06d}.bin", drive.scan(index).xyzi())
    # Written last: its presence with all scans marks the sequence complete.
    (directory / "simulation.json").write_text(json.dumps(asdict(spec), indent=2) + "\n")
    return directory
