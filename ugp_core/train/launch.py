"""Start or resume a run on a KITTI-layout root, or on the simulated stream of the product recipe.

Paper recipe: training pairs are the root's "train" split at `pair_distance` (splits.json of a
simulated root, the KITTI split otherwise), un-augmented on disk and augmented per iteration;
validation pairs are a fixed evenly spaced subset of the "val" split at the same distance.
Product recipe (`TrainConfig.synthetic`): training pairs are simulated on demand (every sensor and
distance, a new world each), validation is the fixed mixed set of `validation_pairs`.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ugp_core.config import UGPConfig, get_config
from ugp_core.data import PairDataset, RegistrationPair, split_sequences

from .checkpoint import LAST_CHECKPOINT, load_checkpoint
from .export_weights import load_weights
from .settings import TrainConfig, get_train_config
from .trainer import Trainer, TrainingResult
from .validation_run import PairSubset


def open_split_pairs(root: str | os.PathLike, split: str, distance: float) -> PairDataset:
    """Un-augmented pairs of one split of a KITTI-layout root."""
    pairs = PairDataset(split_sequences(root, split), distance)
    if len(pairs) == 0:
        raise ValueError(f"{root}: split {split!r} has no pairs at {distance} m")
    return pairs


def _pairs_and_info(
    train_config: TrainConfig, data_root: str | os.PathLike | None
) -> tuple[Sequence[RegistrationPair], Sequence[RegistrationPair], dict[str, Any]]:
    """(training pairs, validation pairs, checkpoint "data" record) of a run."""
    if train_config.synthetic is not None:
        from ugp_core.data.synthetic_pairs import SyntheticPairs, validation_pairs

        val_pairs = validation_pairs(worlds_per_sensor=train_config.val_worlds_per_sensor)
        return (
            SyntheticPairs(train_config.synthetic),
            val_pairs,
            {
                "synthetic": train_config.synthetic.to_dict(),
                "num_train_pairs": None,
                "num_val_pairs": len(val_pairs),
                "val_pairs": [p.sequence for p in val_pairs],
            },
        )
    if data_root is None:
        raise ValueError("no data root given and none stored in the checkpoint")
    train_pairs = open_split_pairs(data_root, "train", train_config.pair_distance)
    val_all = open_split_pairs(data_root, "val", train_config.pair_distance)
    val_pairs = PairSubset(val_all, train_config.val_pairs)
    return (
        train_pairs,
        val_pairs,
        {
            # As given (relative to where training runs), so committed runs name no machine path.
            "root": str(data_root),
            "pair_distance": train_config.pair_distance,
            "train_sequences": [s.name for s in train_pairs.sequences],
            "val_sequences": [s.name for s in val_all.sequences],
            "num_train_pairs": len(train_pairs),
            "num_val_pairs": len(val_pairs),
            "val_pair_indices": val_pairs.indices.tolist(),
        },
    )


def launch_training(
    run_dir: str | os.PathLike,
    data_root: str | os.PathLike | None = None,
    config_name: str | None = None,
    resume: bool = False,
    overrides: dict[str, Any] | None = None,
    max_minutes: float | None = None,
    show_progress: bool = True,
    recipe: str = "paper",
    init_weights: str | os.PathLike | None = None,
    neighbor_limits: tuple[int, ...] | None = None,
    input_voxel_size: float | None = None,
) -> TrainingResult:
    """Train `config_name` (model preset + its TrainConfig for `recipe`, with `overrides`) into
    run_dir; a new run may start from the weights (and config) of a shipping file, init_weights.
    neighbor_limits: a new run's per-stage KPConv neighbour limits, replacing those of its config
    (the weights do not depend on them: a KPConv sums over however many neighbours it gets);
    input_voxel_size: a new run's input grid (PyramidConfig.input_voxel_size), likewise.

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
        if config_name is None or (data_root is None and recipe == "paper"):
            raise ValueError("a new run needs a config name and, for the paper recipe, a data root")
        config = get_config(config_name)
        train_config = get_train_config(config_name, recipe)
    train_config = train_config.replace(**overrides)
    train_pairs, val_pairs, data_info = _pairs_and_info(train_config, data_root)
    initial_state = None
    if init_weights is not None and checkpoint is None:
        package = load_weights(init_weights)
        config, initial_state = UGPConfig.from_dict(package["ugp_config"]), package["state_dict"]
        data_info["init_weights"] = str(init_weights)
    pyramid_changes: dict[str, Any] = {}
    if neighbor_limits is not None:
        pyramid_changes["neighbor_limits"] = tuple(int(k) for k in neighbor_limits)
    if input_voxel_size is not None:
        pyramid_changes["input_voxel_size"] = float(input_voxel_size)
    if pyramid_changes:
        if checkpoint is not None or config is None:
            raise ValueError(
                f"{', '.join(pyramid_changes)} applies to a new run; a resumed run keeps its own"
            )
        pyramid = dataclasses.replace(config.preprocess.pyramid, **pyramid_changes)
        config = config.replace(preprocess=dataclasses.replace(config.preprocess, pyramid=pyramid))
    trainer = Trainer(
        config,
        train_config,
        run_dir,
        train_pairs,
        val_pairs,
        data_info,
        checkpoint=checkpoint,
        show_progress=show_progress,
        initial_state=initial_state,
    )
    del checkpoint  # the trainer holds its own copies of the state dicts
    return trainer.run(max_minutes=max_minutes)
