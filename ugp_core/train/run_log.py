"""The run's JSONL log: one JSON object a line, appended as training goes.

Record kinds (field "kind"):
    "train"      iteration, loss, the loss terms, grad_norm, lr, sec_per_it = data_wait_s + step_s
                 (means over the finite steps since the previous record; data_wait_s > 0: the
                 loader lags), skipped_steps (run total of non-finite steps, no update applied)
    "validation" iteration, RR, RRE, RTE, PIR, IR, ... (see ugp_core.train.validation_run)
    "event"      iteration, message (start, resume, checkpoint, interrupt, finish)

Every record carries "iteration" (optimizer steps completed) and "time" (unix seconds). A resumed
run first drops the records written after its checkpoint (they describe steps that are replayed),
so the log always reads as one uninterrupted run.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path
from typing import Any


def _finite_or_none(value: Any) -> Any:
    # JSON has no NaN/inf; a diverged loss must still be loggable (and visible as null).
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


class RunLog:
    """Append-only JSONL writer; each record is flushed so a killed run loses nothing."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "a", encoding="utf-8")

    def write(self, kind: str, iteration: int, **fields: Any) -> dict[str, Any]:
        record = {"kind": kind, "iteration": int(iteration), "time": time.time()}
        record.update({key: _finite_or_none(value) for key, value in fields.items()})
        self._file.write(json.dumps(record) + "\n")
        self._file.flush()
        return record

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> RunLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_run_log(path: str | os.PathLike) -> list[dict[str, Any]]:
    """All records of a JSONL log, in order; a torn last line (killed mid-write) is skipped."""
    path = Path(path)
    if not path.exists():
        return []
    records = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return records


def truncate_run_log(path: str | os.PathLike, iteration: int) -> list[dict[str, Any]]:
    """Drop the records after `iteration` (rewritten atomically); returns the records kept."""
    path = Path(path)
    kept = [r for r in read_run_log(path) if int(r.get("iteration", 0)) <= iteration]
    if path.exists():
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text("".join(json.dumps(r) + "\n" for r in kept), encoding="utf-8")
        os.replace(tmp, path)
    return kept
