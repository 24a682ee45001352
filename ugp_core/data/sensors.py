"""Spinning LiDAR models: beam elevations, azimuth resolution, range limits, noise and dropout.

- hdl64: Velodyne HDL-64E as on the KITTI car: two laser blocks, the upper 32 beams spaced
  1/3 deg from +2.0 deg, the lower 32 beams ~0.51 deg apart down to -24.8 deg; 0.17 deg azimuth
  steps (10 Hz) -> ~135k rays, ~105-120k returns (sky and dropout take the rest).
- hdl32: Velodyne HDL-32E as on the nuScenes car: 32 beams evenly from -30.67 to +10.67 deg.
  The azimuth step is chosen so a scan keeps ~35k returns like a nuScenes sweep (the upper beams
  mostly see sky).
- vlp16: Velodyne VLP-16 (Puck): 16 beams every 2 deg over +-15 deg, 0.15 deg steps (the
  Puck spinning at 7.5 Hz) -> ~38k rays, ~20-30k returns in a town (half the beams look up).

Motion distortion within a sweep is not modelled (each scan is taken at one pose).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SensorModel:
    name: str
    elevations_deg: tuple[float, ...]   # one per beam, top beam first
    azimuth_resolution_deg: float
    max_range: float                    # m; farther hits give no return
    min_range: float                    # m; closer hits (sensor housing) are discarded
    range_noise_std: float              # m, Gaussian along the beam
    dropout: float                      # probability that any return is lost
    far_dropout: float                  # extra loss probability at max range, grows as (r/max)^2
    mount_height: float                 # sensor origin above the road (m)

    @property
    def num_beams(self) -> int:
        return len(self.elevations_deg)

    @property
    def num_azimuths(self) -> int:
        return int(round(360.0 / self.azimuth_resolution_deg))

    @property
    def rays_per_scan(self) -> int:
        return self.num_beams * self.num_azimuths

    def ray_directions(self, azimuth_phase_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Unit directions in the sensor frame, (A * B, 3) float64, in firing order (column by
        column, all beams of a column together), and the (A * B,) int16 beam index of each ray."""
        elevation = np.deg2rad(np.asarray(self.elevations_deg))
        azimuth = np.deg2rad(azimuth_phase_deg + self.azimuth_resolution_deg * np.arange(self.num_azimuths))
        az, el = np.meshgrid(azimuth, elevation, indexing="ij")
        directions = np.stack(
            [np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1
        ).reshape(-1, 3)
        beams = np.broadcast_to(np.arange(self.num_beams, dtype=np.int16), az.shape).reshape(-1)
        return directions, beams


def _hdl64_elevations() -> tuple[float, ...]:
    upper = np.linspace(2.0, -8.33, 32)
    lower = np.linspace(-8.87, -24.8, 32)
    return tuple(float(round(e, 4)) for e in np.concatenate([upper, lower]))


SENSORS: dict[str, SensorModel] = {
    "hdl64": SensorModel(
        name="hdl64", elevations_deg=_hdl64_elevations(), azimuth_resolution_deg=0.17,
        max_range=120.0, min_range=1.0, range_noise_std=0.02, dropout=0.01, far_dropout=0.25,
        mount_height=1.73,
    ),
    "hdl32": SensorModel(
        name="hdl32", elevations_deg=tuple(float(round(e, 4)) for e in np.linspace(10.67, -30.67, 32)),
        azimuth_resolution_deg=0.25, max_range=80.0, min_range=1.0, range_noise_std=0.02,
        dropout=0.03, far_dropout=0.3, mount_height=1.84,
    ),
    "vlp16": SensorModel(
        name="vlp16", elevations_deg=tuple(float(e) for e in np.linspace(15.0, -15.0, 16)),
        azimuth_resolution_deg=0.15, max_range=100.0, min_range=1.0, range_noise_std=0.03,
        dropout=0.02, far_dropout=0.3, mount_height=1.6,
    ),
}


def get_sensor(name: str) -> SensorModel:
    if name not in SENSORS:
        raise ValueError(f"unknown sensor {name!r}; expected one of {sorted(SENSORS)}")
    return SENSORS[name]
