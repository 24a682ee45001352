"""The paper's results table from per-pair evaluation records.

Rows are conditions (a model variant, a noise level, an estimator, a test sensor), columns the
distance splits: RRE, RTE (means over registered pairs), RRE*, RTE* (over all pairs), RR, then
mRR over the splits and PIR, IR averaged over the row's pairs. Markdown follows the paper's
units: degrees and metres with 3 decimals, RR/mRR/PIR/IR in percent; "--" where a mean is over
no pair (nothing registered), "n/a" where a quantity was not measured.

A record is a dict with at least "condition", "distance", "rre", "rte", and optionally "ir",
"pir" (fractions or None); error records (status "error", rre None) count as unregistered pairs
with infinite errors excluded from RRE*/RTE* (the number of such pairs is reported).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ugp_core.metrics import mean_registration_recall, summarize_registrations

SPLIT_COLUMNS = ("RRE", "RTE", "RRE*", "RTE*", "RR")


@dataclass(frozen=True)
class SplitResult:
    num_pairs: int
    num_failed_runs: int  # pairs with no estimate (error records); counted unregistered in RR
    RR: float  # fraction in [0, 1]
    RRE: float | None  # deg, None when no pair is registered
    RTE: float | None  # m
    RRE_all: float | None  # RRE*, deg, over the pairs with an estimate
    RTE_all: float | None  # RTE*, m
    IR: float | None
    PIR: float | None


@dataclass(frozen=True)
class TableRow:
    label: str
    splits: dict[str, SplitResult]  # distance label ("10") -> result; splits with pairs only
    mRR: float | None
    IR: float | None
    PIR: float | None


@dataclass(frozen=True)
class ResultsTable:
    title: str
    distances: tuple[str, ...]
    rows: tuple[TableRow, ...]
    notes: tuple[str, ...] = field(default=())

    def to_dict(self) -> dict[str, Any]:
        return _json_safe(asdict(self))


def distance_label(distance: float | str) -> str:
    """10.0 -> "10", 12.5 -> "12.5"; a string (a split with no distance, e.g. "all") as is."""
    return distance if isinstance(distance, str) else f"{float(distance):g}"


def split_heading(label: str) -> str:
    """ "10" -> "10m" (a distance split), other labels as they are."""
    try:
        float(label)
    except ValueError:
        return label
    return f"{label}m"


def _none_if_nan(value: float) -> float | None:
    return None if value is None or math.isnan(value) else float(value)


def _mean_of(values: list[float | None]) -> float | None:
    present = [value for value in values if value is not None]
    return float(np.mean(present)) if present else None


def split_result(records: Sequence[dict[str, Any]]) -> SplitResult:
    """Aggregate the records of one split (one row, one distance); needs >= 1 record."""
    measured = [record for record in records if record.get("rre") is not None]
    failed = len(records) - len(measured)
    if measured:
        summary = summarize_registrations(
            [r["rre"] for r in measured], [r["rte"] for r in measured]
        )
        recall = summary["num_registered"] / len(records)
    else:
        summary = {
            "RRE": float("nan"),
            "RTE": float("nan"),
            "RRE*": float("nan"),
            "RTE*": float("nan"),
        }
        recall = 0.0
    return SplitResult(
        num_pairs=len(records),
        num_failed_runs=failed,
        RR=recall,
        RRE=_none_if_nan(summary["RRE"]),
        RTE=_none_if_nan(summary["RTE"]),
        RRE_all=_none_if_nan(summary["RRE*"]),
        RTE_all=_none_if_nan(summary["RTE*"]),
        IR=_mean_of([record.get("ir") for record in measured]),
        PIR=_mean_of([record.get("pir") for record in measured]),
    )


def build_table(
    records: Iterable[dict[str, Any]],
    conditions: Sequence[str],
    distances: Sequence[float | str],
    title: str,
    notes: Sequence[str] = (),
) -> ResultsTable:
    """One row per condition (in the given order), one split per distance."""
    labels = tuple(distance_label(distance) for distance in distances)
    grouped: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for record in records:
        grouped.setdefault((record["condition"], distance_label(record["distance"])), []).append(
            record
        )
    rows = []
    extra_notes = list(notes)
    for condition in conditions:
        splits = {
            label: split_result(grouped[(condition, label)])
            for label in labels
            if (condition, label) in grouped
        }
        missing = [label for label in labels if label not in splits]
        if missing:
            extra_notes.append(
                f"{condition}: no pairs at {', '.join(map(split_heading, missing))}; mRR over the "
                "others"
            )
        row_records = [
            r for label in splits for r in grouped[(condition, label)] if r.get("rre") is not None
        ]
        rows.append(
            TableRow(
                label=condition,
                splits=splits,
                mRR=mean_registration_recall({label: split.RR for label, split in splits.items()})
                if splits
                else None,
                IR=_mean_of([record.get("ir") for record in row_records]),
                PIR=_mean_of([record.get("pir") for record in row_records]),
            )
        )
    return ResultsTable(title=title, distances=labels, rows=tuple(rows), notes=tuple(extra_notes))


def _number(value: float | None, digits: int = 3, percent: bool = False) -> str:
    if value is None:
        return "--"
    return f"{100.0 * value:.1f}" if percent else f"{value:.{digits}f}"


def render_markdown(table: ResultsTable) -> str:
    """The table as GitHub Markdown (paper units), with its notes below."""
    header = ["Model"]
    for label in table.distances:
        header += [f"{split_heading(label)} {column}" for column in SPLIT_COLUMNS]
    header += ["mRR", "PIR", "IR"]
    lines = [f"### {table.title}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in table.rows:
        cells = [row.label]
        for label in table.distances:
            split = row.splits.get(label)
            if split is None:
                cells += ["n/a"] * len(SPLIT_COLUMNS)
            else:
                cells += [
                    _number(split.RRE),
                    _number(split.RTE),
                    _number(split.RRE_all),
                    _number(split.RTE_all),
                    _number(split.RR, percent=True),
                ]
        cells += [_number(row.mRR, percent=True)]
        cells += [
            "n/a" if value is None else _number(value, percent=True) for value in (row.PIR, row.IR)
        ]
        lines.append("| " + " | ".join(cells) + " |")
    counts = ", ".join(
        f"{row.label} @{split_heading(label)}: {split.num_pairs}"
        + (f" ({split.num_failed_runs} failed)" if split.num_failed_runs else "")
        for row in table.rows
        for label, split in row.splits.items()
    )
    lines += [
        "",
        "RRE/RRE* in degrees, RTE/RTE* in metres, RR/mRR/PIR/IR in %. "
        "RRE/RTE over registered pairs (RRE < 5 deg, RTE < 2 m), RRE*/RTE* over all pairs.",
        "",
        f"Pairs: {counts}.",
    ]
    lines += [f"- {note}" for note in table.notes]
    return "\n".join(lines) + "\n"


def _json_safe(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(key): _json_safe(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(item) for item in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
