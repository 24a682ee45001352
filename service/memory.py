"""Give freed heap memory back to the OS after each large request (glibc's malloc_trim).

Decoding an upload frees tens of MB of numpy temporaries, and an encoder run up to its peak;
glibc keeps freed blocks in its heap (the registrar raises its thresholds so that the next cloud
reuses them: ugp_core.pipeline.heap), so without a trim a process that served one large request
stays that large. A refused request's clouds are often still held by the
reference cycle of its exception's traceback, so a garbage collection runs first. Both cost
milliseconds (measured in bench/soak_service.py: a refused 500k-point JSON pair left the process
at 1148 MB until the next request without the collection).
"""

from __future__ import annotations

import gc

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from ugp_core.pipeline.heap import trim_heap


def release_freed_memory() -> None:
    """gc.collect() then trim_heap()."""
    gc.collect()
    trim_heap()


# Smaller bodies leave too little behind to pay for a collection, which holds the GIL (and so the
# event loop) for tens to hundreds of milliseconds in a large process.
RELEASE_AFTER_BODY_BYTES = 1 << 20


class ReleaseMemoryMiddleware:
    """ASGI middleware: collects and trims the heap after every POST whose body reached
    RELEASE_AFTER_BODY_BYTES (the requests that carry real clouds)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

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

        try:
            await self.app(scope, counting_receive, send)
        finally:
            if received >= RELEASE_AFTER_BODY_BYTES:
                release_freed_memory()
