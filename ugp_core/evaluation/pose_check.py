"""Is a pair's ground truth right? ICP (ugp_core.matching.refinement) from the given transform,
and how far it moves.

Poses from SLAM or GNSS/INS are estimates: a loop-closure jump or a drifting segment gives a
"ground truth" that a correct registration would be scored against wrongly. Point-to-plane ICP on
0.3 m voxel means, started at the ground truth, settles on the nearby consistent alignment (point
to point would slide along the scan rings, whose yaw it barely constrains); a pair whose ICP
correction exceeds a bound (or that ICP cannot align at all) is dropped: its ground truth is
either wrong or cannot be confirmed, and neither can score a registration.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ugp_core.data.pairs import LidarSequence, PairDataset, evenly_spaced
from ugp_core.data.registration_pair import RegistrationPair
from ugp_core.geometry import grid_subsample
from ugp_core.matching.refinement import point_to_plane_icp
from ugp_core.metrics import registration_errors

ICP_VOXEL = 0.3  # m
ICP_RADII = (1.0, 0.5, 0.3)  # m: correspondence distance, coarse to fine, ICP_ITERATIONS each
ICP_ITERATIONS = 15
# Share of source voxels within the last radius of a target voxel below which ICP found nothing
# to align. Measured on MulRan OS1-64 keyframes (0.3 m voxels): pairs whose poses ICP confirms
# (corrections <= 0.4 deg / 0.1 m) reach 0.27-0.52 at 10-13 m and 0.15-0.29 at 20-26 m; where
# ICP cannot confirm them the landscape is flat and it wanders by degrees and metres at 0.02-0.1.
MIN_FITNESS = 0.05


@dataclass(frozen=True)
class PoseCheck:
    rotation_deg: float  # ICP correction of the ground truth
    translation_m: float
    fitness: float  # share of source voxels within the finest radius after ICP

    def consistent(self, max_rotation_deg: float = 1.0, max_translation_m: float = 0.3) -> bool:
        return (
            self.fitness >= MIN_FITNESS
            and self.rotation_deg <= max_rotation_deg
            and self.translation_m <= max_translation_m
        )


def check_ground_truth(pair: RegistrationPair) -> PoseCheck:
    """ICP correction of pair.transform (see module docstring)."""
    source = grid_subsample(pair.source, ICP_VOXEL).astype(np.float64)
    target = grid_subsample(pair.target, ICP_VOXEL).astype(np.float64)
    result = point_to_plane_icp(source, target, pair.transform, ICP_RADII, ICP_ITERATIONS)
    rotation, translation = registration_errors(result.transform, pair.transform)
    return PoseCheck(float(rotation), float(translation), result.fitness)


def usable_items(
    dataset: PairDataset, verdicts: dict[tuple[str, int, int], bool] | None = None
) -> list[int]:
    """Items of `dataset` whose ground truth can score a registration: all of them, except in a
    sequence whose poses are estimates (`poses_are_estimates`), where a pair must pass
    check_ground_truth. `verdicts`, (sequence, i, j) -> bool, keeps checks across calls."""
    verdicts = {} if verdicts is None else verdicts
    items = []
    for item, (s, i, j) in enumerate(dataset.index):
        sequence = dataset.sequences[s]
        if getattr(sequence, "poses_are_estimates", False):
            key = (sequence.name, i, j)
            if key not in verdicts:
                verdicts[key] = check_ground_truth(dataset.ground_truth(item)).consistent()
            if not verdicts[key]:
                continue
        items.append(item)
    return items


def evaluated_items(
    dataset: PairDataset,
    max_pairs: int | None,
    verdicts: dict[tuple[str, int, int], bool] | None = None,
) -> tuple[list[int], int]:
    """The items `ugp eval` takes of `dataset`: the usable ones (usable_items), at most
    `max_pairs` of them evenly spaced (None: all); and how many items were not usable."""
    usable = usable_items(dataset, verdicts)
    return [usable[k] for k in evenly_spaced(len(usable), max_pairs)], len(dataset) - len(usable)


def evaluated_pairs(
    sequences: Sequence[LidarSequence], distances: Sequence[float], max_pairs: int | None
) -> tuple[list[tuple[float, PairDataset, int]], dict[float, int]]:
    """What `ugp eval` takes of a drive's sequences at each of `distances` (evaluated_items of
    its PairDataset there): (distance, dataset, item) jobs in distance order, and per distance
    how many pairs were not usable. sequences: as PairDataset takes them."""
    jobs: list[tuple[float, PairDataset, int]] = []
    dropped: dict[float, int] = {}
    for distance in distances:
        dataset = PairDataset(sequences, distance)
        items, dropped[distance] = evaluated_items(dataset, max_pairs)
        jobs += [(distance, dataset, item) for item in items]
    return jobs, dropped
