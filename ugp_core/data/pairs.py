"""Registration pairs from any sequence of posed scans (KITTI layout, nuScenes, simulated).

Pair protocol (GeoTransformer / UGP, after FCGF): walk the frames of a sequence; from the current
frame i take the first later frame j whose sensor position is at least d metres away, emit (i, j),
and continue the walk from j. The ground truth is T = inv(pose_j) @ pose_i with lidar poses
(sensor -> world), so target ~= T @ source.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np

from ugp_core.data.augment import AugmentConfig, RobustnessVariant, apply_variant, augment_pair
from ugp_core.data.registration_pair import RegistrationPair
from ugp_core.geometry.se3 import inverse_transform


class LidarSequence(Protocol):
    """What a pair dataset needs of a sequence (KittiSequence, NuScenesSequence satisfy it)."""

    @property
    def name(self) -> str: ...

    @property
    def num_frames(self) -> int: ...

    def lidar_poses(self) -> np.ndarray: ...

    def read_scan(self, index: int) -> np.ndarray: ...


def make_pair_indices(lidar_poses: np.ndarray, distance: float) -> list[tuple[int, int]]:
    """Frame pairs (i, j), i < j, of the walk described above. lidar_poses: (F, 4, 4)."""
    positions = np.asarray(lidar_poses)[:, :3, 3]
    pairs: list[tuple[int, int]] = []
    current = 0
    while current < len(positions) - 1:
        gaps = np.linalg.norm(positions[current + 1 :] - positions[current], axis=1)
        far = np.flatnonzero(gaps >= distance)
        if not len(far):
            break
        following = current + 1 + int(far[0])
        pairs.append((current, following))
        current = following
    return pairs


def evenly_spaced(count: int, limit: int | None) -> list[int]:
    """Up to `limit` sorted indices spread over range(count) (all of them when limit is None or
    >= count): a deterministic subset that covers every sequence of a split, which a prefix does
    not."""
    if limit is None or limit >= count:
        return list(range(count))
    return sorted({int(index) for index in np.linspace(0, count - 1, max(limit, 0)).round()})


def relative_transform(pose_source: np.ndarray, pose_target: np.ndarray) -> np.ndarray:
    """(4, 4) float64 mapping source sensor coordinates into the target sensor frame."""
    return inverse_transform(pose_target) @ np.asarray(pose_source, np.float64)


class PairDataset:
    """Indexable pairs at one distance over one or more sequences.

    augment: training augmentation (random per item and epoch, see set_epoch);
    variant: a robustness test variant (noise / sparse), fixed per item.
    Items are deterministic given (seed, epoch, index).
    """

    def __init__(
        self,
        sequences: Sequence[LidarSequence],
        distance: float,
        augment: AugmentConfig | None = None,
        variant: RobustnessVariant | None = None,
        seed: int = 0,
    ) -> None:
        self.sequences = list(sequences)
        self.distance = float(distance)
        self.augment = augment
        self.variant = variant
        self.seed = seed
        self.epoch = 0
        self._poses = [sequence.lidar_poses() for sequence in self.sequences]
        self.index: list[tuple[int, int, int]] = [
            (s, i, j)
            for s, poses in enumerate(self._poses)
            for i, j in make_pair_indices(poses, distance)
        ]

    def __len__(self) -> int:
        return len(self.index)

    def set_epoch(self, epoch: int) -> None:
        """Draw fresh augmentations: items depend on (seed, epoch, index)."""
        self.epoch = epoch

    def ground_truth(self, item: int) -> RegistrationPair:
        """The pair without augmentation or variant, scans read from disk."""
        s, i, j = self.index[item]
        poses = self._poses[s]
        sequence = self.sequences[s]
        return RegistrationPair(
            source=sequence.read_scan(i),
            target=sequence.read_scan(j),
            transform=relative_transform(poses[i], poses[j]),
            sequence=sequence.name,
            source_index=i,
            target_index=j,
            distance=float(np.linalg.norm(poses[i][:3, 3] - poses[j][:3, 3])),
        )

    def __getitem__(self, item: int) -> RegistrationPair:
        if not 0 <= item < len(self.index):
            raise IndexError(f"pair {item} out of range (dataset has {len(self.index)} pairs)")
        pair = self.ground_truth(item)
        if self.augment is not None:
            pair = augment_pair(
                pair, np.random.default_rng([self.seed, self.epoch, item]), self.augment
            )
        if self.variant is not None:
            pair = apply_variant(
                pair, self.variant, np.random.default_rng([self.seed, item, 0xBAD])
            )
        return pair
