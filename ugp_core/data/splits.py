"""Train / val / test splits: the KITTI odometry split and the simulated dataset presets.

Simulated splits come from disjoint worlds: each split draws world seeds from its own range, so
no test world (layout, buildings, trees) is ever seen in training. A generated dataset root holds
`splits.json` ({"train": [...], "val": [...], "test": [...]}); a real KITTI root has none and uses
the standard split (train 00-05, val 06-07, test 08-10).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from ugp_core.data.kitti import KittiSequence

SPLIT_NAMES = ("train", "val", "test")
KITTI_SPLITS: dict[str, tuple[str, ...]] = {
    "train": ("00", "01", "02", "03", "04", "05"),
    "val": ("06", "07"),
    "test": ("08", "09", "10"),
}
# World seeds of split s are SPLIT_SEED_BASE[s] + k: disjoint ranges, never shared.
SPLIT_SEED_BASE = {"train": 100_000, "val": 200_000, "test": 300_000}
SPLITS_FILE = "splits.json"


@dataclass(frozen=True)
class SequencePlan:
    sequence: str
    split: str
    style: str
    world_seed: int
    num_frames: int


@dataclass(frozen=True)
class DatasetPreset:
    name: str
    plans: tuple[SequencePlan, ...]

    def split(self, name: str) -> list[str]:
        return [plan.sequence for plan in self.plans if plan.split == name]


def _preset(name: str, splits: dict[str, tuple[tuple[str, ...], int]]) -> DatasetPreset:
    """splits: split -> (styles, frames per sequence); sequence ids are numbered in order."""
    plans = []
    for split in SPLIT_NAMES:
        styles, frames = splits[split]
        for k, style in enumerate(styles):
            plans.append(
                SequencePlan(f"{len(plans):02d}", split, style, SPLIT_SEED_BASE[split] + k, frames)
            )
    return DatasetPreset(name, tuple(plans))


PRESETS: dict[str, DatasetPreset] = {
    # ~2.9k scans a sensor (see docs/data.md for pair counts, time and disk).
    "standard": _preset(
        "standard",
        {
            "train": (
                ("urban", "suburban", "rural", "highway", "urban", "suburban", "rural", "urban"),
                200,
            ),
            "val": (("urban", "rural"), 150),
            "test": (("urban", "suburban", "rural"), 250),
        },
    ),
    # A few minutes' worth for smoke runs and CI.
    "small": _preset(
        "small",
        {
            "train": (("urban", "rural"), 60),
            "val": (("suburban",), 40),
            "test": (("urban",), 60),
        },
    ),
}


def read_splits(root: str | os.PathLike) -> dict[str, list[str]]:
    """Split -> sequence ids of a KITTI-layout root (splits.json, else the KITTI split)."""
    path = Path(root) / SPLITS_FILE
    if path.exists():
        return {k: list(v) for k, v in json.loads(path.read_text()).items()}
    return {k: list(v) for k, v in KITTI_SPLITS.items()}


def split_sequences(root: str | os.PathLike, split: str) -> list[KittiSequence]:
    """KittiSequence objects of one split of a real or simulated KITTI-layout root."""
    splits = read_splits(root)
    if split not in splits:
        raise KeyError(f"{root}: no split {split!r}; has {sorted(splits)}")
    return [KittiSequence(root, sequence) for sequence in splits[split]]
