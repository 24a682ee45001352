"""The pairs of a batch job: a manifest file (CSV or JSONL) or a KITTI-layout sequence.

CSV: one pair a row, `source,target[,transform]`, with an optional header row naming the
columns (`id`, `source`, `target`, `transform`; a header is recognised by its `source` cell).
Without a header the columns are positional: source, target, then either nothing, one cell with
the transform (JSON 4x4 / 16-list, or 16 numbers separated by spaces or semicolons), or 16 cells.
JSONL: one object a line, {"source": ..., "target": ..., "transform": 4x4 or 16 numbers, "id": ...};
blank lines and lines starting with '#' are skipped in both.

Relative scan paths are relative to the manifest's folder. The transform is the ground truth
(target ~= T @ source), row-major. A pair's id defaults to "SOURCE -> TARGET" as written in the
manifest, so a rerun recognises finished pairs even after rows are reordered.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

MANIFEST_COLUMNS = ("id", "source", "target", "transform")
TRANSFORM_NUMBERS = 16


class ManifestError(ValueError):
    """A malformed manifest; the message names the file and the row."""


@dataclass(frozen=True)
class PairSpec:
    pair_id: str
    source: str  # path of the source scan
    target: str  # path of the target scan
    transform: np.ndarray | None = None  # (4, 4) float64 ground truth, target ~= T @ source


def parse_transform(value: Any) -> np.ndarray:
    """A 4x4 nested list, a flat list of 16 numbers, or a string holding either (JSON, or 16
    numbers separated by spaces, commas or semicolons) -> (4, 4) float64. Raises ValueError."""
    if isinstance(value, str):
        text = value.strip()
        if text.startswith("["):
            value = json.loads(text)
        else:
            value = [float(token) for token in text.replace(";", " ").replace(",", " ").split()]
    array = np.asarray(value, dtype=np.float64)
    if array.size != TRANSFORM_NUMBERS:
        raise ValueError(
            f"a transform needs {TRANSFORM_NUMBERS} numbers (4x4 row-major), got {array.size}"
        )
    array = array.reshape(4, 4)
    if not np.all(np.isfinite(array)):
        raise ValueError("the transform has non-finite numbers")
    return array


def read_manifest(path: str | Path) -> list[PairSpec]:
    """Pairs of a .csv or .jsonl/.json manifest, in file order. Raises ManifestError."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        rows = _csv_rows(path)
    elif suffix in (".jsonl", ".json", ".ndjson"):
        rows = _jsonl_rows(path)
    else:
        raise ManifestError(f"{path}: unknown manifest type {suffix!r}; expected .csv or .jsonl")
    pairs = []
    seen: dict[str, int] = {}
    for line_number, row in rows:
        where = f"{path}:{line_number}"
        try:
            pair = _pair_from_row(row, path.parent)
        except (ValueError, KeyError, TypeError) as exc:
            raise ManifestError(f"{where}: {exc}") from exc
        if pair.pair_id in seen:
            raise ManifestError(
                f"{where}: duplicate pair id {pair.pair_id!r} (first on line {seen[pair.pair_id]})"
            )
        seen[pair.pair_id] = line_number
        pairs.append(pair)
    return pairs


def _content_lines(path: Path) -> Iterable[tuple[int, str]]:
    with open(path, encoding="utf-8", newline="") as handle:
        for line_number, line in enumerate(handle, start=1):
            if line.strip() and not line.lstrip().startswith("#"):
                yield line_number, line


def _csv_rows(path: Path) -> list[tuple[int, dict[str, Any]]]:
    rows: list[tuple[int, dict[str, Any]]] = []
    header: list[str] | None = None
    for line_number, line in _content_lines(path):
        cells = [cell.strip() for cell in next(csv.reader([line]))]
        if (
            header is None
            and not rows
            and cells
            and cells[0].lower() in MANIFEST_COLUMNS
            and "source" in (cell.lower() for cell in cells)
        ):
            header = [cell.lower() for cell in cells]
            unknown = set(header) - set(MANIFEST_COLUMNS)
            if unknown:
                raise ManifestError(
                    f"{path}:{line_number}: unknown columns {sorted(unknown)}; known "
                    f"{MANIFEST_COLUMNS}"
                )
            continue
        if header is not None:
            if len(cells) != len(header):
                raise ManifestError(
                    f"{path}:{line_number}: {len(cells)} cells for {len(header)} columns"
                )
            rows.append((line_number, dict(zip(header, cells, strict=True))))
        else:
            rows.append((line_number, _positional_row(path, line_number, cells)))
    return rows


def _positional_row(path: Path, line_number: int, cells: list[str]) -> dict[str, Any]:
    if len(cells) == 2:
        return {"source": cells[0], "target": cells[1]}
    if len(cells) == 3:
        return {"source": cells[0], "target": cells[1], "transform": cells[2]}
    if len(cells) == 2 + TRANSFORM_NUMBERS:
        return {"source": cells[0], "target": cells[1], "transform": cells[2:]}
    raise ManifestError(
        f"{path}:{line_number}: {len(cells)} cells; expected source,target[,transform] or "
        "source,target + 16 numbers"
    )


def _jsonl_rows(path: Path) -> list[tuple[int, dict[str, Any]]]:
    rows = []
    for line_number, line in _content_lines(path):
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            raise ManifestError(f"{path}:{line_number}: invalid JSON ({exc.msg})") from exc
        if not isinstance(row, dict):
            raise ManifestError(
                f"{path}:{line_number}: expected a JSON object with source and target"
            )
        unknown = set(row) - set(MANIFEST_COLUMNS)
        if unknown:
            raise ManifestError(
                f"{path}:{line_number}: unknown keys {sorted(unknown)}; known {MANIFEST_COLUMNS}"
            )
        rows.append((line_number, row))
    return rows


def _pair_from_row(row: dict[str, Any], base: Path) -> PairSpec:
    source, target = str(row["source"]), str(row["target"])
    if not source or not target:
        raise ValueError("empty source or target path")
    transform = row.get("transform")
    pair_id = row.get("id") or f"{source} -> {target}"
    return PairSpec(
        pair_id=str(pair_id),
        source=str(base / source),
        target=str(base / target),
        transform=None if transform in (None, "") else parse_transform(transform),
    )
