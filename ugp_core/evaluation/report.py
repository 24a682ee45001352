"""Write an evaluation's outputs: table.md, table.json, recall_vs_rre.png, recall_vs_rte.png,
error_histograms.png (pairs.jsonl is written by the runner as it goes)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ugp_core.evaluation.plots import plot_error_histograms, plot_recall_curves
from ugp_core.evaluation.tables import ResultsTable, build_table, render_markdown


def write_report(
    records: Sequence[dict[str, Any]],
    conditions: Sequence[str],
    distances: Sequence[float],
    title: str,
    out_dir: str | Path,
    notes: Sequence[str] = (),
    metadata: dict[str, Any] | None = None,
) -> tuple[ResultsTable, list[Path]]:
    """Build the table from the records and write it with the plots; returns (table, paths)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    table = build_table(records, conditions, distances, title, notes)
    markdown_path = out_dir / "table.md"
    markdown_path.write_text(render_markdown(table))
    json_path = out_dir / "table.json"
    json_path.write_text(
        json.dumps(table.to_dict() | {"metadata": metadata or {}}, indent=2, sort_keys=True) + "\n"
    )
    paths = [markdown_path, json_path]
    if records:
        paths += plot_recall_curves(records, conditions, distances, out_dir)
        paths.append(plot_error_histograms(records, conditions, distances, out_dir))
    return table, paths
