"""Can `confidence` be read as a probability, and `ok` be believed: from an evaluation's records.

    reliability_bins   predicted confidence in equal-width bins vs the observed share of
                       registered pairs (RRE < 5 deg and RTE < 2 m) in each: the data of the
                       reliability diagram (plots.plot_reliability)
    ok_table           ok against registered, per table row: ok-precision (ok answers that are
                       correct) and ok-recall (correct answers that are ok)
Pairs the pipeline refused (failed records: no confidence) are left out of both.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

RELIABILITY_BINS = 10


@dataclass(frozen=True)
class ReliabilityBin:
    """Pairs with low <= confidence < high (the last bin includes 1.0); mean_confidence and
    observed (share registered) are None for an empty bin."""

    low: float
    high: float
    count: int
    mean_confidence: float | None
    observed: float | None


def _scored(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in records if r.get("confidence") is not None]


def reliability_bins(
    records: Sequence[dict[str, Any]], bins: int = RELIABILITY_BINS
) -> list[ReliabilityBin]:
    """`bins` equal-width bins over [0, 1] of the records' confidence."""
    scored = _scored(records)
    confidence = np.array([r["confidence"] for r in scored], np.float64)
    registered = np.array([bool(r["registered"]) for r in scored], bool)
    edges = np.linspace(0.0, 1.0, bins + 1)
    index = np.clip(np.searchsorted(edges, confidence, side="right") - 1, 0, bins - 1)
    out = []
    for b in range(bins):
        chosen = index == b
        count = int(chosen.sum())
        out.append(
            ReliabilityBin(
                low=float(edges[b]),
                high=float(edges[b + 1]),
                count=count,
                mean_confidence=float(confidence[chosen].mean()) if count else None,
                observed=float(registered[chosen].mean()) if count else None,
            )
        )
    return out


@dataclass(frozen=True)
class OkTable:
    """Counts of ok x registered over one row's scored pairs."""

    ok_correct: int
    ok_wrong: int
    not_ok_correct: int
    not_ok_wrong: int

    @property
    def precision(self) -> float | None:
        flagged = self.ok_correct + self.ok_wrong
        return self.ok_correct / flagged if flagged else None

    @property
    def recall(self) -> float | None:
        correct = self.ok_correct + self.not_ok_correct
        return self.ok_correct / correct if correct else None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self) | {"ok_precision": self.precision, "ok_recall": self.recall}


def ok_table(records: Sequence[dict[str, Any]]) -> OkTable:
    scored = _scored(records)
    pairs = [(bool(r["ok"]), bool(r["registered"])) for r in scored]
    return OkTable(
        ok_correct=pairs.count((True, True)),
        ok_wrong=pairs.count((True, False)),
        not_ok_correct=pairs.count((False, True)),
        not_ok_wrong=pairs.count((False, False)),
    )


def ok_tables(records: Sequence[dict[str, Any]], conditions: Sequence[str]) -> dict[str, OkTable]:
    """Condition (table row) -> its OkTable over every distance."""
    return {c: ok_table([r for r in records if r["condition"] == c]) for c in conditions}


def _percent(value: float | None) -> str:
    return "n/a" if value is None else f"{100 * value:.1f} %"


def render_ok_markdown(tables: dict[str, OkTable]) -> str:
    """The ok precision / recall table (markdown), one row per condition."""
    lines = [
        "## ok: precision and recall",
        "",
        "| Condition | ok & correct | ok & wrong | not ok & correct | not ok & wrong "
        "| ok-precision | ok-recall |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for condition, t in tables.items():
        lines.append(
            f"| {condition} | {t.ok_correct} | {t.ok_wrong} | {t.not_ok_correct} "
            f"| {t.not_ok_wrong} | {_percent(t.precision)} | {_percent(t.recall)} |"
        )
    return "\n".join(lines) + "\n"
