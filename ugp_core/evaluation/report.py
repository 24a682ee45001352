"""Write an evaluation's outputs: table.md (with the ok precision / recall table), table.json
(with it under "ok"), recall_vs_rre.png, recall_vs_rte.png, error_histograms.png, reliability.png
(pairs.jsonl is written by the runner as it goes)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ugp_core.evaluation.plots import plot_error_histograms, plot_recall_curves, plot_reliability
from ugp_core.evaluation.reliability import ok_tables, render_ok_markdown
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
    oks = ok_tables(records, conditions)
    markdown_path.write_text(render_markdown(table) + "\n" + render_ok_markdown(oks))
    json_path = out_dir / "table.json"
    content = table.to_dict() | {
        "ok": {condition: ok.to_dict() for condition, ok in oks.items()},
        "metadata": metadata or {},
    }
    json_path.write_text(json.dumps(content, indent=2, sort_keys=True) + "\n")
    paths = [markdown_path, json_path]
    if records:
        paths += plot_recall_curves(records, conditions, distances, out_dir)
        paths.append(plot_error_histograms(records, conditions, distances, out_dir))
        paths.append(plot_reliability(records, conditions, out_dir))
    return table, paths
