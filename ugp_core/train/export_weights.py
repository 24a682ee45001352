"""Weights-only model file for shipping (models/ugp_<config>.pt), made from a training checkpoint.

Contents (torch.save of a dict, loadable with weights_only=True: tensors and plain values only):
    "format"      WEIGHTS_FORMAT
    "state_dict"  fp32 model weights (no optimiser moments: ~1/3 of a training checkpoint)
    "ugp_config"  UGPConfig.to_dict() - rebuilds preprocessing, network and matching exactly
    "summary"     training summary: iterations, wall time, data, train config, validation figures
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from .checkpoint import load_checkpoint

WEIGHTS_FORMAT = "ugp-weights-v1"
MAX_SHIPPED_BYTES = 20 * 1024 * 1024  # product limit for the bundled model


def export_weights(
    checkpoint_path: str | os.PathLike,
    out_path: str | os.PathLike,
    max_bytes: int = MAX_SHIPPED_BYTES,
) -> dict[str, Any]:
    """Write the shipping file for a training checkpoint (last.pt or best.pt); returns its summary.

    Raises ValueError (and writes nothing) when the file would exceed `max_bytes`.
    """
    checkpoint = load_checkpoint(checkpoint_path)
    state_dict = {
        name: tensor.detach().to(torch.float32) if tensor.is_floating_point() else tensor.detach()
        for name, tensor in checkpoint["model"].items()
    }
    progress = checkpoint.get("progress", {})
    summary = {
        "source_checkpoint": str(Path(checkpoint_path).name),
        "iteration": int(checkpoint["iteration"]),
        "wall_time_s": float(progress.get("wall_time_s", 0.0)),
        # Wall time per iteration including validation and checkpoint overheads.
        "mean_s_per_iteration": float(progress.get("wall_time_s", 0.0))
        / max(1, int(checkpoint["iteration"])),
        "data": progress.get("data", {}),
        "train_config": checkpoint["train_config"],
        "validation": progress.get("last_validation"),
        "best_validation": progress.get("best_validation"),
        "num_parameters": int(checkpoint["num_parameters"]),
    }
    package = {
        "format": WEIGHTS_FORMAT,
        "state_dict": state_dict,
        "ugp_config": checkpoint["ugp_config"],
        "summary": summary,
    }
    out_path = Path(out_path)
    tmp = out_path.with_name(out_path.name + ".export")
    torch.save(package, tmp)
    size = tmp.stat().st_size
    if size > max_bytes:
        tmp.unlink()
        raise ValueError(
            f"{out_path}: exported weights are {size / 2**20:.1f} MiB, over the "
            f"{max_bytes / 2**20:.0f} MiB limit"
        )
    os.replace(tmp, out_path)
    return summary


def load_weights(path: str | os.PathLike) -> dict[str, Any]:
    """Read a shipping file: {"state_dict", "ugp_config", "summary", "format"} (weights_only)."""
    package = torch.load(Path(path), map_location="cpu", weights_only=True)
    if not isinstance(package, dict) or package.get("format") != WEIGHTS_FORMAT:
        raise ValueError(f"{path}: not a UGP weights file (expected format {WEIGHTS_FORMAT!r})")
    return package


def load_model(path: str | os.PathLike) -> torch.nn.Module:
    """The UGP network of a shipping file, in eval mode (weights + config from the file)."""
    from ugp_core.config import UGPConfig
    from ugp_core.model import UGP

    package = load_weights(path)
    model = UGP(UGPConfig.from_dict(package["ugp_config"]))
    model.load_state_dict(package["state_dict"])
    return model.eval()
