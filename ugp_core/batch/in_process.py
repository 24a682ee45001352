"""Register pairs in this process with one registrar and a per-run encoding cache keyed by path.

A scan that appears in several pairs (consecutive pairs of a drive share one scan) is read and
encoded once while its encoding stays in the LRU cache; pairs in sequence order keep the working
set to a few scans.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from typing import Any

from ugp_core.batch.manifest import PairSpec
from ugp_core.batch.records import done_record, error_record
from ugp_core.config import DEFAULT_ESTIMATOR
from ugp_core.io import PointCloudError, read_points
from ugp_core.pipeline.cache import MIB, EncodingCache
from ugp_core.pipeline.interfaces import ScanMatcher

DEFAULT_CACHE_MB = 1024

# Deterministic per-pair failures: unreadable files, malformed content and scans the pipeline
# refuses. Anything else is a bug and stops the job.
PAIR_ERRORS = (OSError, PointCloudError)


class InProcessBackend:
    def __init__(
        self,
        registrar: ScanMatcher,
        estimator: str = DEFAULT_ESTIMATOR,
        cache_mb: float = DEFAULT_CACHE_MB,
        worker: str = "local",
    ) -> None:
        self.registrar = registrar
        self.estimator = estimator
        self.cache: EncodingCache[Any] = EncodingCache(int(cache_mb * MIB))
        self.worker = worker

    def _encoding(self, path: str) -> tuple[Any, bool]:
        return self.cache.get_or_compute(path, lambda: self.registrar.encode(read_points(path)))

    def register(self, pair: PairSpec) -> dict[str, Any]:
        """The record of one pair (see records.py)."""
        run: dict[str, Any] = {"worker": self.worker}
        start = time.perf_counter()
        try:
            source, run["source_cache_hit"] = self._encoding(pair.source)
            target, run["target_cache_hit"] = self._encoding(pair.target)
            registration = self.registrar.match(source, target, estimator=self.estimator)
        except PAIR_ERRORS as exc:
            return error_record(pair, f"{type(exc).__name__}: {exc}", run)
        run["timings_ms"] = dict(registration.timings_ms) | {
            "pair_total": (time.perf_counter() - start) * 1e3
        }
        return done_record(pair, registration.to_dict(), run)

    def records(self, pairs: Iterable[PairSpec]) -> Iterator[dict[str, Any]]:
        """Records in the order of `pairs`, one at a time."""
        for pair in pairs:
            yield self.register(pair)
