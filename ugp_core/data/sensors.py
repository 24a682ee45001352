"""Spinning LiDAR models: beam elevations, azimuth resolution, range limits, noise and dropout.

- hdl64: Velodyne HDL-64E as on the KITTI car: two laser blocks, the upper 32 beams spaced
  1/3 deg from +2.0 deg, the lower 32 beams ~0.51 deg apart down to -24.8 deg; 0.17 deg azimuth
  steps (10 Hz) -> ~135k rays, ~105-120k returns (sky and dropout take the rest).
- hdl32: Velodyne HDL-32E as on the nuScenes car: 32 beams evenly from -30.67 to +10.67 deg.
  The azimuth step is chosen so a scan keeps ~35k returns like a nuScenes sweep (the upper beams
  mostly see sky).
- vlp16: Velodyne VLP-16 (Puck): 16 beams every 2 deg over +-15 deg, 0.15 deg steps (the
  Puck spinning at 7.5 Hz) -> ~38k rays, ~20-30k returns in a town (half the beams look up).
- vlp32c: Velodyne VLP-32C (Ultra Puck): 32 non-uniform beams from -25 to +15 deg, 1/3 deg apart
  around the horizon (the datasheet's table), 0.2 deg steps.
- os1-64 / os1-128: Ouster OS1 rev. 6/7: 64 beams uniform over +-16.6 deg, 128 beams uniform over
  +-22.5 deg; 1024 columns (0.35 deg); ranges quantised to 1 mm; the MulRan car's mounting.
- pandar64: Hesai Pandar64: 64 beams from -25 to +15 deg, 0.167 deg apart from -6 to +2 deg and
  sparse above and below; 0.2 deg steps.

Realism common to all: range noise, range quantisation, a base dropout plus per-beam dropout
(weak or dead lasers), loss growing with range (sparse far field; optionally a much steeper
falloff, as real scans have), and the ego vehicle's body,
which hides what lies under the roof line (its returns are cropped, as every driver does), and
optionally an azimuth sector hidden by whatever is mounted beside the sensor.
`ugp_core.data.sensor_variants` draws randomised sensors around these tables for training.

Motion distortion within a sweep is not modelled (each scan is taken at one pose).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SensorModel:
    name: str
    elevations_deg: tuple[float, ...]  # one per beam, top beam first
    azimuth_resolution_deg: float
    max_range: float  # m; farther hits give no return
    min_range: float  # m; closer hits (sensor housing) are discarded
    range_noise_std: float  # m, Gaussian along the beam
    dropout: float  # probability that any return is lost
    far_dropout: float  # extra loss probability at max range, grows as (r/max)^2
    mount_height: float  # sensor origin above the road (m)
    range_resolution: float = 0.0  # m; ranges are rounded to multiples of it (0 = exact)
    # (B,) extra loss probability per beam (weak lasers); () = none.
    beam_dropout: tuple[float, ...] = ()
    mount_tilt_deg: tuple[float, float] = (0.0, 0.0)  # roll, pitch of the sensor on the car
    # Ego body box (length, width, height above the road: the bonnet/boot line, the roof itself is
    # under the sensor's lowest beams), centred under the sensor: rays that hit it return nothing.
    ego_box: tuple[float, float, float] = (4.5, 1.8, 1.2)
    # (centre, width) in deg of an azimuth sector that returns nothing (another sensor or a rack
    # in front of this one; MulRan's radar hides ~60 deg ahead of its OS1-64); () = none.
    blocked_sector_deg: tuple[float, ...] = ()
    # (start, scale) in m: beyond `start`, a return is also lost with probability
    # 1 - exp(-((r - start) / scale)^2). Real scans lose far more of their far field than a clean
    # table predicts (dark, wet or grazing surfaces, vegetation, open space behind a kerb):
    # MulRan's keyframes keep 5-15 % of a simulated OS1-64's returns between 20 and 40 m.
    # () = none.
    range_falloff: tuple[float, ...] = ()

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
        azimuth = np.deg2rad(
            azimuth_phase_deg + self.azimuth_resolution_deg * np.arange(self.num_azimuths)
        )
        az, el = np.meshgrid(azimuth, elevation, indexing="ij")
        directions = np.stack(
            [np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1
        ).reshape(-1, 3)
        beams = np.broadcast_to(np.arange(self.num_beams, dtype=np.int16), az.shape).reshape(-1)
        return directions, beams

    def blocked(self, directions: np.ndarray) -> np.ndarray:
        """(R,) bool: sensor-frame directions (R, 3) inside the blocked azimuth sector."""
        if not self.blocked_sector_deg:
            return np.zeros(len(directions), bool)
        centre, width = self.blocked_sector_deg
        azimuth = np.degrees(np.arctan2(directions[:, 1], directions[:, 0]))
        off_centre = (azimuth - centre + 180.0) % 360.0 - 180.0
        return np.abs(off_centre) < width / 2

    def falloff_loss(self, ranges: np.ndarray) -> np.ndarray:
        """(R,) float64 extra loss probability of returns at `ranges` (R,) m."""
        if not self.range_falloff:
            return np.zeros(len(ranges))
        start, scale = self.range_falloff
        beyond = np.clip(np.asarray(ranges, np.float64) - start, 0.0, None) / scale
        return 1.0 - np.exp(-(beyond**2))

    def beam_loss(self) -> np.ndarray:
        """(B,) float64 extra loss probability of each beam (zeros without a beam_dropout table)."""
        if not self.beam_dropout:
            return np.zeros(self.num_beams)
        if len(self.beam_dropout) != self.num_beams:
            raise ValueError(
                f"{self.name}: beam_dropout has {len(self.beam_dropout)} entries for "
                f"{self.num_beams} beams"
            )
        return np.asarray(self.beam_dropout, np.float64)


def _rounded(values) -> tuple[float, ...]:
    return tuple(float(round(float(e), 4)) for e in values)


def _hdl64_elevations() -> tuple[float, ...]:
    upper = np.linspace(2.0, -8.33, 32)
    lower = np.linspace(-8.87, -24.8, 32)
    return _rounded(np.concatenate([upper, lower]))


# Velodyne VLP-32C datasheet table (deg), sorted top beam first.
_VLP32C_ELEVATIONS = _rounded(
    sorted(
        [
            -25.0,
            -15.639,
            -11.31,
            -8.843,
            -7.254,
            -6.148,
            -5.333,
            -4.667,
            -4.0,
            -3.667,
            -3.333,
            -3.0,
            -2.667,
            -2.333,
            -2.0,
            -1.667,
            -1.333,
            -1.0,
            -0.667,
            -0.333,
            0.0,
            0.333,
            0.667,
            1.0,
            1.333,
            1.667,
            2.333,
            3.333,
            4.667,
            7.0,
            10.333,
            15.0,
        ],
        reverse=True,
    )
)


def _pandar64_elevations() -> tuple[float, ...]:
    upper = [15.0, 11.0, 8.0, 5.0, 3.0]
    dense = np.linspace(2.0, -6.0, 49)  # 0.167 deg apart
    lower = [-7.0, -8.0, -9.0, -10.0, -11.0, -12.0, -13.0, -14.0, -19.0, -25.0]
    return _rounded(np.concatenate([upper, dense, lower]))


SENSORS: dict[str, SensorModel] = {
    "hdl64": SensorModel(
        name="hdl64",
        elevations_deg=_hdl64_elevations(),
        azimuth_resolution_deg=0.17,
        max_range=120.0,
        min_range=1.0,
        range_noise_std=0.02,
        dropout=0.01,
        far_dropout=0.25,
        mount_height=1.73,
    ),
    "hdl32": SensorModel(
        name="hdl32",
        elevations_deg=tuple(float(round(e, 4)) for e in np.linspace(10.67, -30.67, 32)),
        azimuth_resolution_deg=0.25,
        max_range=80.0,
        min_range=1.0,
        range_noise_std=0.02,
        dropout=0.03,
        far_dropout=0.3,
        mount_height=1.84,
    ),
    "vlp16": SensorModel(
        name="vlp16",
        elevations_deg=tuple(float(e) for e in np.linspace(15.0, -15.0, 16)),
        azimuth_resolution_deg=0.15,
        max_range=100.0,
        min_range=1.0,
        range_noise_std=0.03,
        dropout=0.02,
        far_dropout=0.3,
        mount_height=1.6,
    ),
    "vlp32c": SensorModel(
        name="vlp32c",
        elevations_deg=_VLP32C_ELEVATIONS,
        azimuth_resolution_deg=0.2,
        max_range=200.0,
        min_range=1.0,
        range_noise_std=0.03,
        dropout=0.02,
        far_dropout=0.3,
        mount_height=1.8,
    ),
    "os1-64": SensorModel(
        name="os1-64",
        elevations_deg=_rounded(np.linspace(16.6, -16.6, 64)),
        azimuth_resolution_deg=360.0 / 1024,
        max_range=120.0,
        min_range=1.0,
        range_noise_std=0.03,
        dropout=0.02,
        far_dropout=0.35,
        mount_height=1.9,
        range_resolution=0.001,
    ),
    "os1-128": SensorModel(
        name="os1-128",
        elevations_deg=_rounded(np.linspace(22.5, -22.5, 128)),
        azimuth_resolution_deg=360.0 / 1024,
        max_range=120.0,
        min_range=1.0,
        range_noise_std=0.03,
        dropout=0.02,
        far_dropout=0.35,
        mount_height=1.9,
        range_resolution=0.001,
    ),
    "pandar64": SensorModel(
        name="pandar64",
        elevations_deg=_pandar64_elevations(),
        azimuth_resolution_deg=0.2,
        max_range=200.0,
        min_range=0.5,
        range_noise_std=0.02,
        dropout=0.01,
        far_dropout=0.25,
        mount_height=1.8,
        range_resolution=0.004,
    ),
}


def get_sensor(name: str) -> SensorModel:
    if name not in SENSORS:
        raise ValueError(f"unknown sensor {name!r}; expected one of {sorted(SENSORS)}")
    return SENSORS[name]
