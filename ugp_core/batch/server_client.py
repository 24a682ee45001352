"""Register pairs against a running UGP service (POST /register, multipart file upload).

Up to `concurrency` requests are in flight at a time (a thread pool sharing one httpx client);
records come back in the order of the pairs, so the results file is the same as in-process. The
service's own encoding cache (keyed by the points' digest) serves scans shared by neighbouring
pairs. A 503 (busy) is retried after its Retry-After; a 4xx other than 401 is the pair's own
problem and becomes an error record; anything else (connection refused, 5xx, 401) stops the job,
so that a rerun retries those pairs instead of recording a transient failure.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from service import API_KEY_HEADER
from ugp_core.batch.manifest import PairSpec
from ugp_core.batch.records import done_record, error_record

T = TypeVar("T")
R = TypeVar("R")


@dataclass(frozen=True)
class ServerConfig:
    url: str
    concurrency: int = 4
    api_key: str | None = None
    timeout_s: float = 300.0  # one registration of two large scans on a busy CPU replica
    max_busy_retries: int = 120  # 503 answers tolerated per pair before giving up
    default_retry_after_s: float = 1.0


class ServerError(RuntimeError):
    """The service failed in a way that is not the pair's fault; the job stops (rerun resumes)."""


def ordered_map(
    executor: ThreadPoolExecutor, fn: Callable[[T], R], items: Iterable[T], window: int
) -> Iterator[R]:
    """fn over items with at most `window` calls submitted ahead, results in input order."""
    pending: deque[Future[R]] = deque()
    try:
        for item in items:
            pending.append(executor.submit(fn, item))
            if len(pending) >= window:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()
    finally:
        for future in pending:
            future.cancel()


class ServerBackend:
    def __init__(self, config: ServerConfig) -> None:
        self.config = config

    def _post(self, client: Any, pair: PairSpec) -> Any:
        files = {
            "source": (
                Path(pair.source).name,
                Path(pair.source).read_bytes(),
                "application/octet-stream",
            ),
            "target": (
                Path(pair.target).name,
                Path(pair.target).read_bytes(),
                "application/octet-stream",
            ),
        }
        for _ in range(self.config.max_busy_retries + 1):
            response = client.post("/register", files=files)
            if response.status_code != 503:
                return response
            time.sleep(
                float(response.headers.get("Retry-After", self.config.default_retry_after_s))
            )
        raise ServerError(f"{self.config.url} stayed busy (503) for pair {pair.pair_id!r}")

    def _register(self, client: Any, pair: PairSpec) -> dict[str, Any]:
        run: dict[str, Any] = {"worker": self.config.url}
        start = time.perf_counter()
        try:
            response = self._post(client, pair)
        except OSError as exc:  # unreadable scan file on this side
            return error_record(pair, f"{type(exc).__name__}: {exc}", run)
        if response.status_code == 200:
            body = response.json()
            run["timings_ms"] = dict(body.get("timings_ms", {})) | {
                "pair_total": (time.perf_counter() - start) * 1e3
            }
            cache = body.get("cache") or {}
            run["source_cache_hit"], run["target_cache_hit"] = (
                cache.get("source_hit"),
                cache.get("target_hit"),
            )
            return done_record(pair, body, run)
        if 400 <= response.status_code < 500 and response.status_code != 401:
            return error_record(pair, f"HTTP {response.status_code}: {_problem(response)}", run)
        raise ServerError(
            f"{self.config.url} answered HTTP {response.status_code}: {_problem(response)}"
        )

    def records(self, pairs: Iterable[PairSpec]) -> Iterator[dict[str, Any]]:
        import httpx

        headers = {API_KEY_HEADER: self.config.api_key} if self.config.api_key else {}
        limits = httpx.Limits(max_connections=self.config.concurrency)
        with httpx.Client(
            base_url=self.config.url, headers=headers, timeout=self.config.timeout_s, limits=limits
        ) as client:
            with ThreadPoolExecutor(
                max_workers=self.config.concurrency, thread_name_prefix="ugp-batch"
            ) as executor:
                try:
                    yield from ordered_map(
                        executor,
                        lambda pair: self._register(client, pair),
                        pairs,
                        2 * self.config.concurrency,
                    )
                except httpx.TransportError as exc:
                    raise ServerError(f"{self.config.url}: {type(exc).__name__}: {exc}") from exc


def _problem(response: Any) -> str:
    """The service's {"error": {field, problem, allowed}} as one line, or the raw text."""
    try:
        error = response.json()["error"]
        return f"{error['field']}: {error['problem']} (allowed: {error['allowed']})"
    except (ValueError, KeyError, TypeError):
        return response.text[:200]
