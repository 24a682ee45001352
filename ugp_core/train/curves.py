"""PNG of the training curves (loss, validation RR), rewritten from the JSONL log records."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

# Moving-average window (in logging steps) of the smoothed loss line; one pair per iteration makes
# the raw loss very noisy.
SMOOTHING_WINDOW = 20


def _moving_average(values: np.ndarray, window: int) -> np.ndarray:
    if len(values) < window:
        return values
    kernel = np.ones(window) / window
    head = np.cumsum(values[: window - 1]) / np.arange(1, window)
    return np.concatenate([head, np.convolve(values, kernel, mode="valid")])


def plot_training_curves(records: list[dict[str, Any]], path: str | os.PathLike) -> None:
    """Write a two-panel PNG: loss vs iteration (raw + smoothed) and validation RR vs iteration.

    records: the run log records (ugp_core.train.run_log); unknown kinds are ignored.
    Written to a temporary file first and renamed, so a viewer never sees a half-written image.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    train = [r for r in records if r.get("kind") == "train" and r.get("loss") is not None]
    val = [r for r in records if r.get("kind") == "validation" and r.get("RR") is not None]

    fig, (ax_loss, ax_rr) = plt.subplots(1, 2, figsize=(11, 4))
    if train:
        its = np.array([r["iteration"] for r in train])
        loss = np.array([r["loss"] for r in train], dtype=np.float64)
        ax_loss.plot(its, loss, color="tab:blue", alpha=0.3, lw=0.8, label="loss")
        ax_loss.plot(
            its,
            _moving_average(loss, SMOOTHING_WINDOW),
            color="tab:blue",
            lw=1.6,
            label=f"loss (mean of {SMOOTHING_WINDOW})",
        )
        ax_loss.legend(loc="upper right")
    ax_loss.set_xlabel("iteration")
    ax_loss.set_ylabel("training loss")
    ax_loss.grid(alpha=0.3)

    if val:
        its = [r["iteration"] for r in val]
        ax_rr.plot(its, [100.0 * r["RR"] for r in val], "o-", color="tab:green", label="val RR")
        ax_rr.legend(loc="lower right")
    if train:  # same iteration axis on both panels
        ax_rr.set_xlim(ax_loss.get_xlim())
    ax_rr.set_ylim(-2, 102)
    ax_rr.set_xlabel("iteration")
    ax_rr.set_ylabel("validation RR (%)")
    ax_rr.grid(alpha=0.3)

    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    os.replace(tmp, path)
