"""Start or resume a run on a KITTI-layout root (real KITTI odometry or `ugp dataset` output).

Training pairs: the root's "train" split at `pair_distance` (splits.json of a simulated root, the
KITTI split otherwise), un-augmented on disk and augmented per iteration. Validation pairs: a fixed
evenly spaced subset of the "val" split at the same distance.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ugp_core.config import get_config
from ugp_core.data import PairDataset, split_sequences

from .checkpoint import LAST_CHECKPOINT, load_checkpoint
from .settings import TrainConfig, get_train_config
from .trainer import Trainer, TrainingResult
from .validation import PairSubset


def open_split_pairs(root: str | os.PathLike, split: str, distance: float) -> PairDataset:
    """Un-augmented pairs of one split of a KITTI-layout root."""
    pairs = PairDataset(split_sequences(root, split), distance)
    if len(pairs) == 0:
        raise ValueError(f"{root}: split {split!r} has no pairs at {distance} m")
    return pairs


def launch_training(
    run_dir: str | os.PathLike,
    data_root: str | os.PathLike | None = None,
    config_name: str | None = None,
    resume: bool = False,
    overrides: dict[str, Any] | None = None,
    max_minutes: float | None = None,
    show_progress: bool = True,
) -> TrainingResult:
    """Train `config_name` (model preset + its TrainConfig with `overrides`) into run_dir.

    resume=True continues run_dir/last.pt; config and data root then default to the checkpoint's.
    """
    overrides = dict(overrides or {})
    checkpoint = None
    if resume:
        checkpoint = load_checkpoint(Path(run_dir) / LAST_CHECKPOINT)
        train_config = TrainConfig.from_dict(checkpoint["train_config"])
        if data_root is None:
            data_root = checkpoint["progress"]["data"].get("root")
        config = None  # the trainer takes it from the checkpoint
    else:
        if config_name is None or data_root is None:
            raise ValueError("a new run needs a config name and a data root")
        config = get_config(config_name)
        train_config = get_train_config(config_name)
    train_config = train_config.replace(**overrides)
    if data_root is None:
        raise ValueError("no data root given and none stored in the checkpoint")
    train_pairs = open_split_pairs(data_root, "train", train_config.pair_distance)
    val_all = open_split_pairs(data_root, "val", train_config.pair_distance)
    val_pairs = PairSubset(val_all, train_config.val_pairs)
    data_info = {
        "root": str(Path(data_root).resolve()),
        "pair_distance": train_config.pair_distance,
        "train_sequences": [s.name for s in train_pairs.sequences],
        "val_sequences": [s.name for s in val_all.sequences],
        "num_train_pairs": len(train_pairs),
        "num_val_pairs": len(val_pairs),
        "val_pair_indices": val_pairs.indices.tolist(),
    }
    trainer = Trainer(config, train_config, run_dir, train_pairs, val_pairs, data_info,
                      checkpoint=checkpoint, show_progress=show_progress)
    del checkpoint  # the trainer holds its own copies of the state dicts
    return trainer.run(max_minutes=max_minutes)
