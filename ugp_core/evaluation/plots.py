"""PNG plots of an evaluation: registration recall against the RRE and RTE thresholds (the
paper's Fig. 5: one threshold swept, the other held at its standard 5 deg / 2 m), and histograms
of the per-pair errors. matplotlib (Agg backend) is imported on first use.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ugp_core.evaluation.tables import distance_label, split_heading
from ugp_core.metrics import MAX_RRE_DEG, MAX_RTE_M, is_registered


@dataclass(frozen=True)
class PlotConfig:
    rre_thresholds_deg: tuple[float, ...] = tuple(np.round(np.linspace(0.25, 10.0, 40), 3))
    rte_thresholds_m: tuple[float, ...] = tuple(np.round(np.linspace(0.05, 4.0, 80), 3))
    histogram_bins: int = 40
    max_histogram_rre_deg: float = 10.0  # larger errors go into the last bin (failures)
    max_histogram_rte_m: float = 4.0
    dpi: int = 110


def recall_curve(
    rre: np.ndarray, rte: np.ndarray, thresholds: Sequence[float], swept: str
) -> np.ndarray:
    """RR at each threshold of the swept error ("rre" in deg or "rte" in m), the other error held
    at its standard limit. rre, rte: (P,) float64 (inf for pairs with no estimate).
    Returns (len(thresholds),) float64 fractions."""
    rre = np.asarray(rre, np.float64)
    rte = np.asarray(rte, np.float64)
    if swept == "rre":
        return np.array(
            [np.mean(is_registered(rre, rte, max_rre=t, max_rte=MAX_RTE_M)) for t in thresholds]
        )
    if swept == "rte":
        return np.array(
            [np.mean(is_registered(rre, rte, max_rre=MAX_RRE_DEG, max_rte=t)) for t in thresholds]
        )
    raise ValueError(f"swept must be 'rre' or 'rte', got {swept!r}")


def _errors(records: Sequence[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """(rre, rte) arrays, inf for records without an estimate."""
    rre = np.array([np.inf if r.get("rre") is None else r["rre"] for r in records], np.float64)
    rte = np.array([np.inf if r.get("rte") is None else r["rte"] for r in records], np.float64)
    return rre, rte


def _series(records, conditions, distances):
    """(label, records) per condition x distance that has records."""
    out = []
    for condition in conditions:
        for distance in distances:
            label = distance_label(distance)
            chosen = [
                r
                for r in records
                if r["condition"] == condition and distance_label(r["distance"]) == label
            ]
            if chosen:
                name = (
                    f"{condition} @{split_heading(label)}"
                    if len(conditions) > 1
                    else f"@{split_heading(label)}"
                )
                out.append((name, chosen))
    return out


def plot_recall_curves(
    records: Sequence[dict[str, Any]],
    conditions: Sequence[str],
    distances: Sequence[float],
    out_dir: str | Path,
    config: PlotConfig = PlotConfig(),
) -> list[Path]:
    """Write recall_vs_rre.png and recall_vs_rte.png; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    series = _series(records, conditions, distances)
    paths = []
    for swept, thresholds, unit, standard in (
        ("rre", config.rre_thresholds_deg, "RRE threshold (deg)", MAX_RRE_DEG),
        ("rte", config.rte_thresholds_m, "RTE threshold (m)", MAX_RTE_M),
    ):
        figure, axes = plt.subplots(figsize=(6.5, 4.5), dpi=config.dpi)
        for name, chosen in series:
            rre, rte = _errors(chosen)
            axes.plot(thresholds, 100.0 * recall_curve(rre, rte, thresholds, swept), label=name)
        axes.axvline(standard, color="grey", linestyle=":", linewidth=1)
        other = f"RTE < {MAX_RTE_M:g} m" if swept == "rre" else f"RRE < {MAX_RRE_DEG:g} deg"
        axes.set_xlabel(unit)
        axes.set_ylabel("registration recall (%)")
        axes.set_title(f"Registration recall vs {swept.upper()} threshold ({other})")
        axes.set_ylim(0, 101)
        axes.grid(alpha=0.3)
        axes.legend(fontsize=8)
        figure.tight_layout()
        path = out_dir / f"recall_vs_{swept}.png"
        figure.savefig(path)
        plt.close(figure)
        paths.append(path)
    return paths


def plot_error_histograms(
    records: Sequence[dict[str, Any]],
    conditions: Sequence[str],
    distances: Sequence[float],
    out_dir: str | Path,
    config: PlotConfig = PlotConfig(),
) -> Path:
    """Write error_histograms.png (RRE and RTE per series, errors beyond the range in the last
    bin); returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    figure, (rre_axes, rte_axes) = plt.subplots(1, 2, figsize=(12, 4.5), dpi=config.dpi)
    for name, chosen in _series(records, conditions, distances):
        rre, rte = _errors(chosen)
        rre_axes.hist(
            np.minimum(rre, config.max_histogram_rre_deg),
            bins=config.histogram_bins,
            range=(0, config.max_histogram_rre_deg),
            histtype="step",
            label=name,
        )
        rte_axes.hist(
            np.minimum(rte, config.max_histogram_rte_m),
            bins=config.histogram_bins,
            range=(0, config.max_histogram_rte_m),
            histtype="step",
            label=name,
        )
    rre_axes.set_xlabel(f"RRE (deg; last bin >= {config.max_histogram_rre_deg:g})")
    rte_axes.set_xlabel(f"RTE (m; last bin >= {config.max_histogram_rte_m:g})")
    for axes in (rre_axes, rte_axes):
        axes.set_ylabel("pairs")
        axes.grid(alpha=0.3)
        axes.legend(fontsize=8)
    figure.tight_layout()
    path = out_dir / "error_histograms.png"
    figure.savefig(path)
    plt.close(figure)
    return path


def plot_reliability(
    records: Sequence[dict[str, Any]],
    conditions: Sequence[str],
    out_dir: str | Path,
    config: PlotConfig = PlotConfig(),
) -> Path:
    """Write reliability.png: per condition, the observed share of registered pairs against the
    mean predicted confidence of each confidence bin (reliability.reliability_bins; on the
    diagonal: confidence is P(correct)), and the pair count per bin; returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ugp_core.evaluation.reliability import reliability_bins

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    figure, (curve_axes, count_axes) = plt.subplots(1, 2, figsize=(12, 4.5), dpi=config.dpi)
    curve_axes.plot([0, 1], [0, 1], color="grey", linestyle="--", label="calibrated")
    for condition in conditions:
        bins = reliability_bins([r for r in records if r["condition"] == condition])
        filled = [b for b in bins if b.count]
        if not filled:
            continue
        curve_axes.plot(
            [b.mean_confidence for b in filled],
            [b.observed for b in filled],
            marker="o",
            label=condition,
        )
        count_axes.step(
            [b.low for b in bins] + [1.0],
            [b.count for b in bins] + [bins[-1].count],
            where="post",
            label=condition,
        )
    curve_axes.set_xlabel("predicted confidence (bin mean)")
    curve_axes.set_ylabel("observed share registered")
    curve_axes.set_title("Reliability diagram")
    count_axes.set_xlabel("confidence")
    count_axes.set_ylabel("pairs per bin")
    for axes in (curve_axes, count_axes):
        axes.set_xlim(0, 1)
        axes.grid(alpha=0.3)
        axes.legend(fontsize=8)
    figure.tight_layout()
    path = out_dir / "reliability.png"
    figure.savefig(path)
    plt.close(figure)
    return path
