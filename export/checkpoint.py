"""Load the torch model to export from a shipping weights file or a training checkpoint."""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ugp_core.config import UGPConfig
from ugp_core.model import UGP

_READ_CHUNK = 1 << 20


@dataclass(frozen=True)
class LoadedCheckpoint:
    model: UGP  # eval mode
    sha256: str  # of the checkpoint file
    training: dict[str, Any]  # training summary (data, iterations, validation) for the metadata


def file_sha256(path: str | os.PathLike) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        while chunk := handle.read(_READ_CHUNK):
            digest.update(chunk)
    return digest.hexdigest()


def load_checkpoint_model(path: str | os.PathLike) -> LoadedCheckpoint:
    """models/*.pt (ugp_core.train.export_weights format) or a training last.pt / best.pt.
    Raises ValueError for any other file."""
    from ugp_core.train.checkpoint import load_checkpoint
    from ugp_core.train.export_weights import load_weights

    path = Path(path)
    try:
        package = load_weights(path)
        state_dict, config_dict, training = (
            package["state_dict"],
            package["ugp_config"],
            package["summary"],
        )
    except Exception as weights_error:  # noqa: BLE001 - any failure means "not this format"
        try:
            checkpoint = load_checkpoint(path)
        except Exception as checkpoint_error:  # noqa: BLE001
            raise ValueError(
                f"{path}: neither a UGP weights file ({weights_error}) nor a training checkpoint "
                f"({checkpoint_error})"
            ) from checkpoint_error
        state_dict, config_dict = checkpoint["model"], checkpoint["ugp_config"]
        training = {
            "iteration": int(checkpoint["iteration"]),
            "progress": checkpoint.get("progress", {}),
        }
    model = UGP(UGPConfig.from_dict(config_dict))
    model.load_state_dict(state_dict)
    return LoadedCheckpoint(model=model.eval(), sha256=file_sha256(path), training=training)
