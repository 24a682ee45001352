"""Registration pairs simulated on demand: a new world, sensor and distance for every pair.

The product training recipe draws from an unbounded stream instead of a pool on disk: pair k is
simulated from world seed `world_seed_base + k` (a world of a random style, ~1 s), seen by a real
sensor table or a randomised variant of one (`ugp_core.data.sensor_variants`), with the two scans
a random distance apart along the drive. Everything is a pure function of (config, k), so a
resumed run replays the same stream, and the validation set is the same on every machine.

Simulating needs open3d (the `sim` extra), imported on first use: the config alone does not.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ugp_core.data.pairs import relative_transform
from ugp_core.data.registration_pair import RegistrationPair
from ugp_core.data.sensor_variants import randomized_sensor
from ugp_core.data.sensors import SensorModel, get_sensor
from ugp_core.data.world import STYLES

# Sensors of the product recipe's training stream; hdl32 is held out of training entirely, so the
# cross-sensor figures include a sensor the model never saw (nor any variant of).
TRAIN_SENSORS = ("hdl64", "vlp16", "vlp32c", "os1-64", "os1-128", "pandar64")
HELD_OUT_SENSORS = ("hdl32",)
# World seeds of the streams: far from the dataset presets' split ranges (1e5-3e5 + k).
TRAIN_WORLD_SEEDS = 10_000_000
VAL_WORLD_SEEDS = 20_000_000
# Styles of the validation worlds, fixed so that validation figures stay comparable across runs
# and releases when a style is added to training.
VALIDATION_STYLES = ("urban", "suburban", "rural", "highway")
DRIVE_FRAMES = 80  # >= 64 m of drive at the slowest style speed (8 m/s, 10 Hz)


@dataclass(frozen=True)
class SyntheticPairConfig:
    """What the stream draws from."""

    sensors: tuple[str, ...] = TRAIN_SENSORS
    randomized_share: float = 0.5  # share of pairs seen by a randomised variant of the table
    styles: tuple[str, ...] = tuple(STYLES)
    distance_range: tuple[float, float] = (5.0, 40.0)  # m between the scans, uniform
    world_seed_base: int = TRAIN_WORLD_SEEDS

    def __post_init__(self) -> None:
        for sensor in self.sensors:
            get_sensor(sensor)
        unknown = [s for s in self.styles if s not in STYLES]
        if unknown or not self.styles or not self.sensors:
            raise ValueError(f"need sensors and styles from {sorted(STYLES)}; unknown: {unknown}")
        low, high = self.distance_range
        if not 0 < low <= high:
            raise ValueError(f"distance_range must be 0 < low <= high, got {self.distance_range}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SyntheticPairConfig:
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


def frames_apart(poses: np.ndarray, distance: float, rng: np.random.Generator) -> tuple[int, int]:
    """(i, j), i < j: a random frame i and the first later frame at least `distance` m away
    (the farthest pair of the drive when it is shorter). poses: (F, 4, 4)."""
    positions = poses[:, :3, 3]
    to_last = np.linalg.norm(positions - positions[-1], axis=1)
    starts = np.flatnonzero(to_last[:-1] >= distance)
    i = int(rng.choice(starts)) if len(starts) else 0
    gaps = np.linalg.norm(positions[i + 1 :] - positions[i], axis=1)
    far = np.flatnonzero(gaps >= distance)
    j = i + 1 + (int(far[0]) if len(far) else int(gaps.argmax()))
    return i, j


def simulate_pair(
    style: str,
    sensor: SensorModel,
    world_seed: int,
    distance: float,
    rng: np.random.Generator,
    name: str,
) -> RegistrationPair:
    """Two scans of one simulated drive about `distance` m apart, with their ground truth."""
    from ugp_core.data.sequence import SimulatedDrive, SimulationSpec

    drive = SimulatedDrive(
        SimulationSpec(style, sensor.name.rstrip("~"), DRIVE_FRAMES, world_seed), sensor=sensor
    )
    i, j = frames_apart(drive.poses, distance, rng)
    return RegistrationPair(
        source=drive.scan(i).points,
        target=drive.scan(j).points,
        transform=relative_transform(drive.poses[i], drive.poses[j]),
        sequence=name,
        source_index=i,
        target_index=j,
        distance=float(np.linalg.norm(drive.poses[i][:3, 3] - drive.poses[j][:3, 3])),
    )


class SyntheticPairs:
    """The unbounded training stream: `pairs[k]` is pair k (any k >= 0), simulated on access.

    `indexed_by_iteration` tells the training loop to read pair k at iteration k (there is no
    epoch to permute)."""

    indexed_by_iteration = True

    def __init__(self, config: SyntheticPairConfig = SyntheticPairConfig()) -> None:
        self.config = config

    def __len__(self) -> int:
        return np.iinfo(np.int64).max

    def __getitem__(self, index: int) -> RegistrationPair:
        c = self.config
        world_seed = c.world_seed_base + int(index)
        rng = np.random.default_rng([world_seed, 0x9A1])
        style = str(rng.choice(c.styles))
        sensor = get_sensor(str(rng.choice(c.sensors)))
        if rng.random() < c.randomized_share:
            sensor = randomized_sensor(sensor, rng)
        distance = float(rng.uniform(*c.distance_range))
        return simulate_pair(style, sensor, world_seed, distance, rng, f"synthetic-{index}")


def validation_pairs(
    sensors: tuple[str, ...] = TRAIN_SENSORS + HELD_OUT_SENSORS,
    distances: tuple[float, ...] = (10.0, 20.0, 30.0, 40.0),
    worlds_per_sensor: int = 1,
) -> list[RegistrationPair]:
    """The fixed mixed validation set: every sensor's real table (no variants) at every
    distance, `worlds_per_sensor` worlds each, styles in turn; worlds disjoint from training."""
    pairs = []
    styles = VALIDATION_STYLES
    for s, sensor in enumerate(sensors):
        for w in range(worlds_per_sensor):
            world = s * worlds_per_sensor + w
            for distance in distances:
                rng = np.random.default_rng([VAL_WORLD_SEEDS, world, int(distance * 10)])
                pairs.append(
                    simulate_pair(
                        styles[world % len(styles)],
                        get_sensor(sensor),
                        VAL_WORLD_SEEDS + world,
                        distance,
                        rng,
                        f"val-{sensor}-{world}-{distance:g}m",
                    )
                )
    return pairs
