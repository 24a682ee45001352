"""Training checkpoints: everything needed to continue a run exactly where it stopped.

A checkpoint is a dict saved with torch.save:
    "format"        CHECKPOINT_FORMAT
    "iteration"     optimizer steps completed
    "model"         model.state_dict()
    "num_parameters" trainable parameter count (the state dict also holds buffers)
    "optimizer"     optimizer.state_dict()   (Adam moments + step counts)
    "scheduler"     scheduler.state_dict()   (the step LR schedule position)
    "model_config"  ModelConfig.to_dict()
    "train_config"  TrainConfig.to_dict()
    "rng"           python / numpy / torch global RNG states
    "progress"      best validation RR so far, wall time spent, ... (plain Python values)

Data order and augmentation do not need saved state: both are pure functions of (seed, iteration)
(ugp_core.train.pair_order), so restarting the sampler at the saved iteration replays them.
"""

from __future__ import annotations

import os
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

CHECKPOINT_FORMAT = "ugp-train-checkpoint-v1"
LAST_CHECKPOINT = "last.pt"
BEST_CHECKPOINT = "best.pt"
VALIDATED_DIR = "validated"  # it_N.pt: the checkpoint of each validation


def capture_rng_state() -> dict[str, Any]:
    """Global RNG states (python, numpy, torch CPU) as picklable values."""
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
    }


def restore_rng_state(state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])


def save_checkpoint(path: str | os.PathLike, checkpoint: dict[str, Any]) -> Path:
    """Write atomically: save to a temporary file in the same directory, fsync, then rename.

    A crash or Ctrl-C during the write leaves the previous checkpoint intact.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as handle:
        torch.save(checkpoint, handle)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    return path


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Load a training checkpoint onto the CPU; raises ValueError for a file of another kind."""
    path = Path(path)
    # weights_only=False: the checkpoint holds RNG states and config dicts (our own files only).
    checkpoint = torch.load(path, map_location="cpu", weights_only=False)
    if not isinstance(checkpoint, dict) or checkpoint.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(
            f"{path}: not a UGP training checkpoint (expected format {CHECKPOINT_FORMAT!r})"
        )
    return checkpoint
