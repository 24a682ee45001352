"""The ego drive: a smooth speed profile along the route's ego lane, with lane wander and body
vibration, giving one lidar pose (sensor -> world) per frame.

The sensor frame follows the Velodyne/KITTI convention: x forward, y left, z up, origin at the
sensor, `mount_height` above the road along the road's surface normal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ugp_core.data.world import World
from ugp_core.data.world.roads import ROAD_SAMPLE_SPACING


@dataclass(frozen=True)
class DriveConfig:
    frame_rate_hz: float = 10.0
    speed_period_s: tuple[float, float] = (8.0, 25.0)  # periods of the speed fluctuations
    lane_wander: float = 0.25  # amplitude of lateral drift in the lane (m)
    lane_wander_wavelength: tuple[float, float] = (40.0, 140.0)
    vibration_deg: float = 0.2  # roll / pitch jitter of the body


def speed_profile(
    rng: np.random.Generator, speed_range: tuple[float, float], num_frames: int, config: DriveConfig
) -> np.ndarray:
    """(F,) float64 speeds (m/s) that wander smoothly within speed_range."""
    t = np.arange(num_frames) / config.frame_rate_hz
    periods = rng.uniform(*config.speed_period_s, 2)
    wave = sum(np.sin(2 * np.pi * t / p + rng.uniform(0, 2 * np.pi)) for p in periods) / 2
    return speed_range[0] + (speed_range[1] - speed_range[0]) * (0.5 + 0.5 * wave)


def drive_stations(speeds: np.ndarray, config: DriveConfig) -> np.ndarray:
    """(F,) float64 distance (m) travelled at each frame, starting at 0."""
    return np.concatenate([[0.0], np.cumsum(speeds[:-1]) / config.frame_rate_hz])


def _interpolate(path: np.ndarray, stations: np.ndarray) -> np.ndarray:
    index = np.clip(stations / ROAD_SAMPLE_SPACING, 0.0, len(path) - 1.001)
    k = index.astype(np.int64)
    w = (index - k)[:, None]
    return path[k] * (1 - w) + path[k + 1] * w


def _surface_normals(world: World, xy: np.ndarray, step: float = 1.0) -> np.ndarray:
    dx = world.ground.road_height(xy + (step, 0)) - world.ground.road_height(xy - (step, 0))
    dy = world.ground.road_height(xy + (0, step)) - world.ground.road_height(xy - (0, step))
    normals = np.c_[-dx / (2 * step), -dy / (2 * step), np.ones(len(xy))]
    return normals / np.linalg.norm(normals, axis=1, keepdims=True)


def _small_rotation(roll: float, pitch: float) -> np.ndarray:
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    return ry @ rx


def drive_poses(
    world: World,
    stations: np.ndarray,
    mount_height: float,
    rng: np.random.Generator,
    config: DriveConfig,
) -> np.ndarray:
    """(F, 4, 4) float64 lidar poses (sensor -> world) at route stations drive_start + stations."""
    route = world.network.route
    route_stations = world.drive_start + stations
    tangents, normals = route.frames
    wavelength = rng.uniform(*config.lane_wander_wavelength)
    wander = config.lane_wander * np.sin(
        2 * np.pi * route_stations / wavelength + rng.uniform(0, 2 * np.pi)
    )
    lane = route.lane_offset(world.ego_lane)
    centre = _interpolate(route.centerline, route_stations)
    left = _interpolate(normals, route_stations)
    forward = _interpolate(tangents, route_stations)
    xy = centre + left * (lane + wander)[:, None]
    up = _surface_normals(world, xy)
    z = world.ground.road_height(xy)
    poses = np.tile(np.eye(4), (len(stations), 1, 1))
    vibration = np.deg2rad(config.vibration_deg)
    for i in range(len(stations)):
        f = np.r_[forward[i], 0.0]
        f -= up[i] * (f @ up[i])
        f /= np.linalg.norm(f)
        rotation = np.c_[f, np.cross(up[i], f), up[i]]
        rotation = rotation @ _small_rotation(*rng.normal(0.0, vibration, 2))
        poses[i, :3, :3] = rotation
        poses[i, :3, 3] = np.r_[xy[i], z[i]] + up[i] * mount_height
    return poses
