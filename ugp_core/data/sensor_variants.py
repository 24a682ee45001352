"""Randomised spinning LiDARs around the real beam tables, so training never sees one sensor.

A variant keeps a real table's character (where its beams are dense) and changes what differs
between units and cars: how many beams a scan keeps, the vertical field of view and its centre,
the azimuth resolution, the mount height (1.4-2.2 m) and tilt (a few degrees), the range noise and
quantisation, which lasers are weak or dead, whether something mounted beside the sensor
hides an azimuth sector, how steeply the far field thins out, and whether the scan reaches us
filtered like a SLAM keyframe (every n-th return kept, a blind radius around the car).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ugp_core.data.sensors import SensorModel

EGO_CLEARANCE = 0.2  # m between the ego body's top and the sensor origin


@dataclass(frozen=True)
class SensorVariation:
    """Ranges the variants are drawn from (uniform unless said otherwise)."""

    keep_every_other_beam: float = 0.25  # probability of halving the beam count
    fov_scale: tuple[float, float] = (0.85, 1.15)  # elevations scaled about their centre
    fov_shift_deg: tuple[float, float] = (-2.0, 2.0)  # then shifted
    azimuth_scale: tuple[float, float] = (0.7, 1.6)  # azimuth step multiplied by
    mount_height: tuple[float, float] = (1.4, 2.2)  # m above the road
    max_tilt_deg: float = 3.0  # roll and pitch, each
    range_noise_std: tuple[float, float] = (0.01, 0.05)
    range_resolutions: tuple[float, ...] = (0.0, 0.001, 0.002, 0.004, 0.01)
    dropout: tuple[float, float] = (0.0, 0.06)
    weak_beam_share: tuple[float, float] = (0.0, 0.15)  # share of beams that lose many returns
    weak_beam_loss: tuple[float, float] = (0.3, 1.0)  # their extra loss (1 = dead)
    blocked_sector_probability: float = 0.3  # an azimuth sector returns nothing
    blocked_sector_width_deg: tuple[float, float] = (20.0, 120.0)  # centred anywhere
    # Steep far-field loss (SensorModel.range_falloff). Without it the model matched a real
    # road onto itself: simulated boulevard pairs 20 m apart, thinned like MulRan, registered
    # 4 of 10 (10 of 10 unthinned), the rest off by the distance driven.
    range_falloff_probability: float = 0.6
    range_falloff_start: tuple[float, float] = (5.0, 15.0)  # m
    range_falloff_scale: tuple[float, float] = (10.0, 40.0)  # m
    # SLAM keyframes (FAST-LIO's point_filter_num, blind): a share of returns kept, none near.
    keyframe_probability: float = 0.25
    keyframe_keep: tuple[float, float] = (0.2, 0.5)
    keyframe_min_range: tuple[float, float] = (1.0, 4.0)  # m


def randomized_sensor(
    base: SensorModel, rng: np.random.Generator, variation: SensorVariation = SensorVariation()
) -> SensorModel:
    """A random variant of `base`, named "<base>~"; deterministic given rng."""
    v = variation
    elevations = np.asarray(base.elevations_deg, np.float64)
    if len(elevations) >= 32 and rng.random() < v.keep_every_other_beam:
        elevations = elevations[int(rng.integers(2)) :: 2]
    centre = 0.5 * (elevations.max() + elevations.min())
    elevations = (
        centre + (elevations - centre) * rng.uniform(*v.fov_scale) + rng.uniform(*v.fov_shift_deg)
    )
    elevations = np.clip(elevations, -60.0, 60.0)
    beam_loss = np.zeros(len(elevations))
    weak = rng.random(len(elevations)) < rng.uniform(*v.weak_beam_share)
    beam_loss[weak] = rng.uniform(*v.weak_beam_loss, int(weak.sum()))
    mount_height = float(rng.uniform(*v.mount_height))
    length, width, body = base.ego_box
    blocked: tuple[float, ...] = ()
    if rng.random() < v.blocked_sector_probability:
        blocked = (
            float(rng.uniform(-180.0, 180.0)),
            float(rng.uniform(*v.blocked_sector_width_deg)),
        )
    falloff: tuple[float, ...] = ()
    if rng.random() < v.range_falloff_probability:
        falloff = (
            float(rng.uniform(*v.range_falloff_start)),
            float(rng.uniform(*v.range_falloff_scale)),
        )
    dropout, min_range = float(rng.uniform(*v.dropout)), base.min_range
    if rng.random() < v.keyframe_probability:
        dropout = 1.0 - (1.0 - dropout) * float(rng.uniform(*v.keyframe_keep))
        min_range = max(min_range, float(rng.uniform(*v.keyframe_min_range)))
    return replace(
        base,
        name=f"{base.name}~",
        elevations_deg=tuple(float(e) for e in elevations),
        azimuth_resolution_deg=float(base.azimuth_resolution_deg * rng.uniform(*v.azimuth_scale)),
        range_noise_std=float(rng.uniform(*v.range_noise_std)),
        range_resolution=float(rng.choice(v.range_resolutions)),
        dropout=dropout,
        min_range=min_range,
        beam_dropout=tuple(float(b) for b in beam_loss),
        mount_height=mount_height,
        mount_tilt_deg=tuple(float(t) for t in rng.uniform(-v.max_tilt_deg, v.max_tilt_deg, 2)),
        ego_box=(length, width, min(body, mount_height - EGO_CLEARANCE)),
        blocked_sector_deg=blocked,
        range_falloff=falloff,
    )
