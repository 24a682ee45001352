"""Training of the UGP network (torch): settings, data stream, loop, checkpoints, validation.

    from ugp_core.train import launch_training
    launch_training("runs/compact", "data/sim/hdl64", "compact", max_minutes=90)

`ugp train` (ugp_core.commands.train) is the command-line front; `export_weights` writes the
small weights-only file that ships under models/.
"""

from .checkpoint import BEST_CHECKPOINT, LAST_CHECKPOINT, load_checkpoint, save_checkpoint
from .export_weights import MAX_SHIPPED_BYTES, export_weights, load_model, load_weights
from .launch import launch_training, open_split_pairs
from .settings import TRAIN_CONFIGS, TrainConfig, get_train_config
from .trainer import Trainer, TrainingResult
from .validation_run import PairSubset, validate

__all__ = [
    "BEST_CHECKPOINT",
    "LAST_CHECKPOINT",
    "MAX_SHIPPED_BYTES",
    "PairSubset",
    "TRAIN_CONFIGS",
    "TrainConfig",
    "Trainer",
    "TrainingResult",
    "export_weights",
    "get_train_config",
    "launch_training",
    "load_checkpoint",
    "load_model",
    "load_weights",
    "open_split_pairs",
    "save_checkpoint",
    "validate",
]
