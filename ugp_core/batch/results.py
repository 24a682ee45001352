"""The resumable JSONL results file of a batch job: one record a line, one line a pair.

Every line is flushed and fsync'ed as it is written, so a crash or Ctrl-C loses at most the pair
in flight. On resume the file is read back, a torn last line (the process died mid-write) is cut
off, and the pairs whose records are present are skipped.

Determinism: every field of a record except `run` depends only on the inputs and the model, and
records are written in manifest order, so a killed-and-resumed job and an uninterrupted one give
the same file once `run` is dropped. `run` holds what varies between executions: wall-clock
timings, cache hits, the worker. Use `comparable_records` to compare two result files.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

RUN_FIELD = "run"  # the one non-deterministic field of a record


class ResultsFileError(ValueError):
    """A results file that cannot be resumed onto; the message names the file and line."""


class ResultsFile:
    """Append-only JSONL of records keyed by their "pair_id"."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def load(self) -> dict[str, dict[str, Any]]:
        """pair_id -> record of the complete lines; cuts a torn last line off the file.

        Raises ResultsFileError for an unreadable line before the last one (not a crash's doing: the
        file was edited or mixed up, and resuming onto it would hide that)."""
        if not self.path.exists():
            return {}
        data = self.path.read_bytes()
        lines = data.splitlines(keepends=True)
        records: dict[str, dict[str, Any]] = {}
        good_end = 0
        for number, line in enumerate(lines, start=1):
            try:
                record = json.loads(line) if line.endswith(b"\n") else None
            except json.JSONDecodeError:
                record = None
            if record is None:
                if number < len(lines):
                    raise ResultsFileError(
                        f"{self.path}:{number}: not a JSON record; fix or remove the line to resume"
                    )
                break
            records[str(record["pair_id"])] = record
            good_end += len(line)
        if good_end < len(data):
            with open(self.path, "r+b") as handle:
                handle.truncate(good_end)
                os.fsync(handle.fileno())
        return records

    def append(self, record: dict[str, Any]) -> None:
        """Write one record as a line, durably (flush + fsync) before returning."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        line = json.dumps(record, sort_keys=True, allow_nan=False) + "\n"
        with open(self.path, "a", encoding="utf-8") as handle:
            handle.write(line)
            handle.flush()
            os.fsync(handle.fileno())


def comparable_records(path: str | Path) -> list[dict[str, Any]]:
    """The records of a results file in file order, without their `run` field."""
    with open(path, encoding="utf-8") as handle:
        return [
            {key: value for key, value in json.loads(line).items() if key != RUN_FIELD}
            for line in handle
            if line.strip()
        ]
