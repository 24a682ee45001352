"""Analytic 64-beam-like LiDAR scan (numpy only): the export's tracing and parity clouds,
benchmarks and neighbour-limit calibration.

A spinning sensor 1.73 m above a ground plane casts rays at 64 elevations (-24.8..+2 deg, the
HDL-64E span) x `num_azimuths` azimuths; each ray returns its first hit among the ground, random
axis-aligned boxes (cars, buildings), vertical cylinders (poles, trunks) and spherical tree
canopies within max_range, plus Gaussian range noise. Canopy returns penetrate the foliage by a
random depth, because vegetation gives volumetric (not surface) returns in real scans and is what
fills most stage-0 voxels off the ground. Not a simulator (ugp_core.data has that): just a cloud
with the density fall-off, ground rings, occlusion and vertical structure of an outdoor scan
(~125k points, ~25k after 0.3 m voxelisation with the defaults).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ScanConfig:
    num_beams: int = 64
    min_elevation_deg: float = -24.8
    max_elevation_deg: float = 2.0
    num_azimuths: int = 2000  # 64 x 2000 = 128k rays; sky misses leave ~125k points
    sensor_height: float = 1.73  # m above the ground (KITTI HDL-64E mount)
    max_range: float = 120.0  # m
    range_noise: float = 0.02  # m, 1 sigma
    canopy_penetration: float = 1.5  # m, returns spread uniformly this deep into a canopy
    num_cars: int = 60
    num_buildings: int = 8
    num_poles: int = 80
    num_trees: int = 160
    scene_half_extent: float = 70.0  # m, objects placed in this square around the sensor


def _ray_box(origin, dirs, lo, hi):
    """Entry distance of rays (R, 3) into the box [lo, hi]: (R,), inf where missed."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (lo - origin) / dirs
        t1 = (hi - origin) / dirs
    t_near = np.nanmax(np.minimum(t0, t1), axis=1)
    t_far = np.nanmin(np.maximum(t0, t1), axis=1)
    return np.where((t_near <= t_far) & (t_near > 0), t_near, np.inf)


def _ray_vertical_cylinder(origin, dirs, centre_xy, radius, height):
    """First hit of rays (R, 3) with a vertical cylinder standing on the ground: (R,)."""
    d_xy, o_xy = dirs[:, :2], origin[:2] - centre_xy
    a = np.einsum("ij,ij->i", d_xy, d_xy)
    b = 2.0 * d_xy @ o_xy
    disc = b**2 - 4 * a * (o_xy @ o_xy - radius**2)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(disc)) / (2 * a)
    z = origin[2] + t * dirs[:, 2]
    return np.where((disc >= 0) & (t > 0) & (z >= 0) & (z <= height), t, np.inf)


def _ray_sphere(origin, dirs, centre, radius):
    """First hit of unit rays (R, 3) with a sphere: (R,), inf where missed."""
    oc = origin - centre
    b = dirs @ oc
    disc = b**2 - (oc @ oc - radius**2)
    with np.errstate(invalid="ignore"):
        t = -b - np.sqrt(disc)
    return np.where((disc >= 0) & (t > 0), t, np.inf)


def analytic_scan(seed: int = 0, config: ScanConfig = ScanConfig()) -> np.ndarray:
    """One scan in the sensor frame: (N, 3) float32."""
    rng = np.random.default_rng(seed)
    elevation = np.deg2rad(
        np.linspace(config.min_elevation_deg, config.max_elevation_deg, config.num_beams)
    )
    azimuth = np.linspace(0, 2 * np.pi, config.num_azimuths, endpoint=False)
    el, az = np.meshgrid(elevation, azimuth, indexing="ij")
    dirs = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1)
    dirs = dirs.reshape(-1, 3)
    origin = np.array([0.0, 0.0, config.sensor_height])  # world frame: ground at z = 0

    def place(n, min_dist):
        xy = rng.uniform(-config.scene_half_extent, config.scene_half_extent, (n, 2))
        return xy[np.linalg.norm(xy, axis=1) > min_dist]

    with np.errstate(divide="ignore"):
        t = np.where(dirs[:, 2] < 0, -config.sensor_height / dirs[:, 2], np.inf)
    boxes = [
        (xy, rng.uniform([1.6, 1.6, 1.4], [4.5, 4.5, 2.0])) for xy in place(config.num_cars, 4.0)
    ]
    boxes += [
        (xy, rng.uniform([8.0, 8.0, 5.0], [25.0, 25.0, 20.0]))
        for xy in place(config.num_buildings, 25.0)
    ]
    for xy, size in boxes:
        lo = np.array([*(xy - size[:2] / 2), 0.0])
        hi = np.array([*(xy + size[:2] / 2), size[2]])
        t = np.minimum(t, _ray_box(origin, dirs, lo, hi))
    for xy in place(config.num_poles, 3.0):
        radius, height = rng.uniform(0.1, 0.4), rng.uniform(3.0, 9.0)
        t = np.minimum(t, _ray_vertical_cylinder(origin, dirs, xy, radius, height))
    canopy = np.zeros(len(t), dtype=bool)
    for xy in place(config.num_trees, 5.0):
        trunk_height, crown = rng.uniform(1.5, 3.5), rng.uniform(1.5, 4.0)
        t = np.minimum(t, _ray_vertical_cylinder(origin, dirs, xy, 0.25, trunk_height))
        t_crown = _ray_sphere(origin, dirs, np.array([*xy, trunk_height + crown]), crown)
        canopy |= t_crown < t
        t = np.minimum(t, t_crown)
    depth = rng.normal(0.0, config.range_noise, len(t))
    depth += np.where(canopy, rng.uniform(0.0, config.canopy_penetration, len(t)), 0.0)
    valid = t < config.max_range
    points = dirs[valid] * (t[valid] + depth[valid])[:, None]  # sensor frame
    return points.astype(np.float32)
