"""The bounded inference pool: at most N registrations at once, a bounded wait, a quick 503 beyond.

A request is first *admitted* (once its body has arrived, see service.body_budget):
at most `max_concurrent + max_queued` requests are admitted at once, the rest are refused at
once. An admitted request then waits at most `queue_wait_s` for one of the `max_concurrent`
slots of the thread pool, and is refused if none frees in time. Both refusals raise
`Overloaded`, an ApiError answered as 503 with Retry-After.

Create it inside the running event loop (the app's lifespan): its semaphore belongs to that loop.
"""

from __future__ import annotations

import asyncio
import math
import time
import traceback
from collections.abc import AsyncIterator, Callable
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import asynccontextmanager
from typing import TypeVar

from service.errors import ApiError
from service.memory import IdleRelease
from service.monitoring import ServiceMetrics

T = TypeVar("T")


class Overloaded(ApiError):
    """503 with Retry-After: the service is busy, not the request wrong."""

    def __init__(self, reason: str, retry_after_s: int) -> None:
        problems = {
            "queue_full": "busy: the inference queue is full",
            "queue_wait": "busy: no inference slot freed within the queue wait limit",
            "body_bytes": "busy: too many request body bytes are being received or served",
        }
        super().__init__(
            503,
            "service",
            problems[reason],
            f"retry after {retry_after_s} s, or another replica",
            headers={"Retry-After": str(retry_after_s)},
        )
        self.reason = reason


class InferenceLimiter:
    def __init__(
        self,
        max_concurrent: int,
        max_queued: int,
        queue_wait_s: float,
        metrics: ServiceMetrics,
        idle_release: IdleRelease,
    ) -> None:
        """idle_release: held while each job runs; a job that ran the encoder freed up to its
        peak (a 0.85 MB JSON pair of 650 superpoints: +260 MB left in glibc's free lists
        without a trim, measured), so every job marks it dirty."""
        self._max_admitted = max_concurrent + max_queued
        self._queue_wait_s = queue_wait_s
        self._slots = asyncio.Semaphore(max_concurrent)
        self._executor = ThreadPoolExecutor(
            max_workers=max_concurrent, thread_name_prefix="ugp-inference"
        )
        # One companion thread per slot: a running job may hand it one piece of its own work (the
        # second scan's encoding), so a lone request uses two cores and the bound stays per job.
        self._companions = ThreadPoolExecutor(
            max_workers=max_concurrent, thread_name_prefix="ugp-companion"
        )
        self._admitted = 0  # touched only on the event loop thread
        self._last_inference_s = 0.0
        self._metrics = metrics
        self._idle_release = idle_release

    @property
    def retry_after_s(self) -> int:
        """Whole seconds a refused client should wait: about one inference's duration."""
        return max(1, math.ceil(self._last_inference_s))

    @asynccontextmanager
    async def admit(self) -> AsyncIterator[None]:
        """Hold an admission for the request's lifetime; raises Overloaded when the queue is
        full."""
        if self._admitted >= self._max_admitted:
            self._metrics.overload_refusals.labels(reason="queue_full").inc()
            raise Overloaded("queue_full", self.retry_after_s)
        self._admitted += 1
        self._metrics.requests_admitted.inc()
        try:
            yield
        finally:
            self._admitted -= 1
            self._metrics.requests_admitted.dec()

    async def run(self, work: Callable[[], T]) -> tuple[T, float]:
        """Run `work()` in the pool once a slot frees.

        Returns (result, seconds waited for the slot).

        Raises Overloaded if no slot frees within the queue wait limit.
        """
        start = time.perf_counter()
        try:
            await asyncio.wait_for(self._slots.acquire(), timeout=self._queue_wait_s)
        except TimeoutError:
            self._metrics.overload_refusals.labels(reason="queue_wait").inc()
            raise Overloaded("queue_wait", self.retry_after_s) from None
        waited_s = time.perf_counter() - start
        loop = asyncio.get_running_loop()
        self._metrics.inferences_running.inc()
        self._idle_release.hold()
        future = self._executor.submit(self._timed, work)
        # Free the slot when the work really ends, even if the request is cancelled meanwhile
        # (a client that disconnects cannot make the pool run more than max_concurrent jobs).
        future.add_done_callback(lambda _: _call_soon_if_open(loop, self._release))
        return await asyncio.wrap_future(future), waited_s

    def beside(self, work: Callable[[], T]) -> Future[T]:
        """Start `work()` on a companion thread; only for a job running in the pool, which must
        wait for the returned future (done or cancelled) before it ends."""
        return self._companions.submit(_run_releasing_frames, work)

    def _timed(self, work: Callable[[], T]) -> T:
        start = time.perf_counter()
        try:
            return _run_releasing_frames(work)
        finally:
            self._last_inference_s = time.perf_counter() - start

    def _release(self) -> None:
        self._metrics.inferences_running.dec()
        self._slots.release()
        self._idle_release.let_go(dirty=True)

    def close(self) -> None:
        self._executor.shutdown(wait=False, cancel_futures=True)
        self._companions.shutdown(wait=False, cancel_futures=True)


def _run_releasing_frames(work: Callable[[], T]) -> T:
    """work(), dropping the locals of the frames of an exception it raises and of the exceptions
    it was raised from or during: a refusal's tracebacks would keep them (a refused 500k-point
    cloud's preprocessed pyramid, about 0.9 GB) alive as long as anything holds the error; the
    work is over, so they can go now.

    The chained ones matter: ApiError is raised `from None` while handling the encoder's
    InvalidPointCloud, and that context's traceback reaches the frames holding the pyramid. Its
    holders (the awaiting asyncio future, the cache's future) outlive the collection run after the
    response, so without this the pyramid stayed until the next collection (+400 MB, measured).
    """
    try:
        return work()
    except BaseException as error:
        _clear_chained_frames(error)
        raise


def _clear_chained_frames(error: BaseException) -> None:
    seen: set[int] = set()
    pending: list[BaseException | None] = [error]
    while pending:
        current = pending.pop()
        if current is None or id(current) in seen:
            continue
        seen.add(id(current))
        traceback.clear_frames(current.__traceback__)
        pending += [current.__cause__, current.__context__]


def _call_soon_if_open(loop: asyncio.AbstractEventLoop, callback: Callable[[], object]) -> None:
    try:
        loop.call_soon_threadsafe(callback)
    except (
        RuntimeError
    ):  # the loop closed at shutdown while the job ran: its slot no longer matters
        pass
