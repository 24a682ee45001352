"""Run a batch job: skip finished pairs, stream records into the resumable JSONL, draw failures.

Any backend with `records(pairs) -> Iterator[record]` yielding in the order of `pairs` works:
in-process (in_process.py), a running service (server_client.py), a Ray pool (ray_runner.py).
Because each run writes the pending pairs in manifest order and a previous run's finished pairs
are a manifest-order prefix (or, after manifest edits, any subset), a killed-and-resumed job
ends with the same records as an uninterrupted one (see results.py for the `run` field).
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from tqdm import tqdm

from ugp_core.batch.manifest import PairSpec
from ugp_core.batch.records import is_failed
from ugp_core.batch.results import RUN_FIELD, ResultsFile


class Backend(Protocol):
    def records(self, pairs: Iterable[PairSpec]) -> Iterator[dict[str, Any]]: ...


@dataclass(frozen=True)
class BatchOutcome:
    total: int  # pairs in the job
    skipped: int  # already in the results file before this run
    written: int  # records this run wrote
    views: tuple[Path, ...]  # pictures of failed pairs written by this run
    seconds: float = 0.0  # wall time of this run's registrations
    scans: int = 0  # distinct scans in this run's pairs
    encodes: int = 0  # encodings this run computed (cache misses; hits cost none)

    def throughput(self) -> str:
        """One line: pairs and scans per second of this run, and encodes per scan."""
        if not self.written or self.seconds <= 0:
            return "this run registered no pairs"
        pairs_per_s, scans_per_s = self.written / self.seconds, self.scans / self.seconds
        return (
            f"this run: {self.written} pairs in {self.seconds:.1f} s "
            f"({pairs_per_s:.2f} pairs/s, {scans_per_s:.2f} scans/s); "
            f"{self.encodes} encodes for {self.scans} distinct scans "
            f"({self.encodes / max(self.scans, 1):.2f} per scan)"
        )


def view_path(views_dir: Path, record: dict[str, Any]) -> Path:
    """A file name for a pair's picture: its id with path separators and spaces replaced."""
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in record["pair_id"])
    return views_dir / f"{safe}.png"


def draw_failed_pair(record: dict[str, Any], views_dir: Path) -> Path | None:
    """BEV picture of a failed registration (None for pairs with no transform to show)."""
    if record["transform"] is None:
        return None
    import numpy as np

    from ugp_core.io import read_points
    from ugp_core.visualization import render_registration_bev

    errors = (
        "" if record["rre"] is None else f", RRE {record['rre']:.2f} deg, RTE {record['rte']:.2f} m"
    )
    title = f"{record['pair_id']}: ok={record['ok']}, confidence {record['confidence']:.2f}{errors}"
    return render_registration_bev(
        read_points(record["source"]),
        read_points(record["target"]),
        np.asarray(record["transform"]),
        view_path(views_dir, record),
        title=title,
    )


def run_batch(
    pairs: list[PairSpec],
    backend: Backend,
    results_path: str | Path,
    views_dir: str | Path | None = None,
    progress: bool = True,
) -> BatchOutcome:
    """Register the pairs not yet in results_path, appending one durable line per pair."""
    results = ResultsFile(results_path)
    done = results.load()
    pending = [pair for pair in pairs if pair.pair_id not in done]
    views: list[Path] = []
    written = encodes = 0
    scans: set[str] = set()
    start = time.perf_counter()
    bar = tqdm(
        total=len(pairs),
        initial=len(pairs) - len(pending),
        desc="register",
        unit="pair",
        disable=not progress,
    )
    try:
        for record in backend.records(pending):
            results.append(record)
            written += 1
            scans.update((str(record["source"]), str(record["target"])))
            run = record.get(RUN_FIELD, {})
            encodes += sum(run.get(f"{part}_cache_hit") is False for part in ("source", "target"))
            if views_dir is not None and is_failed(record):
                drawn = draw_failed_pair(record, Path(views_dir))
                if drawn is not None:
                    views.append(drawn)
            bar.update(1)
    finally:
        bar.close()
    return BatchOutcome(
        total=len(pairs),
        skipped=len(pairs) - len(pending),
        written=written,
        views=tuple(views),
        seconds=time.perf_counter() - start,
        scans=len(scans),
        encodes=encodes,
    )
