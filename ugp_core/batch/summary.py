"""The end-of-job summary of a results file: counts, recall against the ground truth (the eval
table) when the manifest had it, and the median time per pair."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ugp_core.batch.results import RUN_FIELD
from ugp_core.evaluation.tables import ResultsTable, build_table, render_markdown

ALL_PAIRS_SPLIT = "all"
BATCH_CONDITION = "UGP"


def ground_truth_table(
    records: Sequence[dict[str, Any]], split: float | str = ALL_PAIRS_SPLIT
) -> ResultsTable | None:
    """The eval table over the records that have a ground truth (None if none has)."""
    with_gt = [record for record in records if record["gt_transform"] is not None]
    if not with_gt:
        return None
    rows = [
        {"condition": BATCH_CONDITION, "distance": split, "rre": r["rre"], "rte": r["rte"]}
        for r in with_gt
    ]
    return build_table(
        rows, [BATCH_CONDITION], [split], title="Batch results against the ground truth"
    )


def median_pair_ms(records: Sequence[dict[str, Any]]) -> float | None:
    totals = [
        r[RUN_FIELD]["timings_ms"]["pair_total"]
        for r in records
        if "timings_ms" in r.get(RUN_FIELD, {})
    ]
    return float(np.median(totals)) if totals else None


def render_summary(
    records: Sequence[dict[str, Any]],
    skipped: int,
    written: int,
    split: float | str = ALL_PAIRS_SPLIT,
) -> str:
    """Human-readable summary of all records of the results file (this run and earlier ones)."""
    done = [record for record in records if record["status"] == "done"]
    errors = [record for record in records if record["status"] != "done"]
    lines = [
        f"pairs: {len(records)} ({skipped} already done before this run, {written} registered now)",
        f"registered by the pipeline: {len(done)}, ok: {sum(record['ok'] for record in done)}, "
        f"errors: {len(errors)}",
    ]
    for record in errors[:5]:
        lines.append(f"  error {record['pair_id']}: {record['error']}")
    if len(errors) > 5:
        lines.append(f"  ... {len(errors) - 5} more errors in the results file")
    median = median_pair_ms(records)
    if median is not None:
        lines.append(f"median time per pair: {median:.0f} ms")
    table = ground_truth_table(records, split)
    if table is not None:
        lines += ["", render_markdown(table)]
    return "\n".join(lines) + "\n"
