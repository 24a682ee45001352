"""Give freed memory back to the OS once the service falls idle (gc, then glibc's malloc_trim).

Decoding an upload frees tens of MB of numpy temporaries, and an encoder run up to its peak;
glibc keeps freed blocks in its heap (the registrar raises its thresholds so that the next cloud
reuses them: ugp_core.pipeline.heap), so without a release a process that served one large
request stays that large. A refused request's clouds are often still held by the reference cycle
of its exception's traceback, so a garbage collection runs first (measured in
bench/soak_service.py: a refused 500k-point JSON pair left the process at 1148 MB until the next
request without the collection).

The release waits until nothing has run for UGP_MEMORY_RELEASE_IDLE_S: while requests follow
each other, the next one reuses the memory the last one freed instead of faulting it in afresh
(releasing before every sample-pair registration made it 1002 against 865 ms median, 6 each,
alternated in one process, training paused on the 2-core VM).
"""

from __future__ import annotations

import asyncio
import gc
from collections.abc import Callable

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from ugp_core.pipeline.heap import trim_heap


def release_freed_memory() -> None:
    """gc.collect() then trim_heap()."""
    gc.collect()
    trim_heap()


# Smaller bodies leave too little behind to pay for a collection, which holds the GIL (and so the
# event loop) for tens to hundreds of milliseconds in a large process.
RELEASE_AFTER_BODY_BYTES = 1 << 20


class IdleRelease:
    """Runs `release` once nothing holds it for `delay_s` after work that left memory behind.

    Requests and inference jobs hold it while they run (`hold`, then `let_go`, on the event loop
    thread); a hold cancels a release that was waiting. `let_go(dirty=True)` says the work freed
    memory worth releasing (an encoder run, a large body); the release then runs on the loop's
    default executor once the holds have been gone for delay_s (0: at the next loop turn)."""

    def __init__(self, delay_s: float, release: Callable[[], None] = release_freed_memory) -> None:
        if not delay_s >= 0:
            raise ValueError(f"delay_s must be >= 0, got {delay_s}")
        self._delay_s = delay_s
        self._release = release
        self._holds = 0
        self._dirty = False
        self._waiting: asyncio.TimerHandle | None = None

    def hold(self) -> None:
        self._holds += 1
        if self._waiting is not None:
            self._waiting.cancel()
            self._waiting = None

    def let_go(self, dirty: bool) -> None:
        self._holds -= 1
        self._dirty |= dirty
        if self._holds == 0 and self._dirty and self._waiting is None:
            loop = asyncio.get_running_loop()
            self._waiting = loop.call_later(self._delay_s, self._start_release, loop)

    def _start_release(self, loop: asyncio.AbstractEventLoop) -> None:
        self._waiting = None
        self._dirty = False
        loop.run_in_executor(None, self._release)


class ReleaseMemoryMiddleware:
    """ASGI middleware: every POST holds `idle_release` while it runs, and marks it dirty when
    its body reached RELEASE_AFTER_BODY_BYTES (the requests that carry real clouds). Other
    methods pass through: health probes must not put the release off."""

    def __init__(self, app: ASGIApp, idle_release: IdleRelease) -> None:
        self.app = app
        self.idle_release = idle_release

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] != "POST":
            await self.app(scope, receive, send)
            return
        received = 0

        async def counting_receive() -> Message:
            nonlocal received
            message = await receive()
            received += len(message.get("body", b""))
            return message

        self.idle_release.hold()
        try:
            await self.app(scope, counting_receive, send)
        finally:
            self.idle_release.let_go(dirty=received >= RELEASE_AFTER_BODY_BYTES)
