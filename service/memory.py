"""Give freed heap memory back to the OS after each request (glibc's malloc_trim).

Decoding an upload frees tens of MB of numpy temporaries; glibc keeps freed blocks in its heap
(its mmap threshold rises after the first large free), so without a trim a process that served
one large request stays that large. The trim costs about a millisecond.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from collections.abc import Callable

from starlette.types import ASGIApp, Receive, Scope, Send


def _malloc_trim() -> Callable[[], None]:
    """malloc_trim(0) of the C library, or a no-op where there is none (musl, macOS)."""
    name = ctypes.util.find_library("c")
    try:
        trim = ctypes.CDLL(name).malloc_trim if name else None
    except (OSError, AttributeError):
        trim = None
    if trim is None:
        return lambda: None
    return lambda: trim(0)


release_freed_memory = _malloc_trim()


class ReleaseMemoryMiddleware:
    """ASGI middleware: trims the heap after every POST (the requests that carry clouds)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            await self.app(scope, receive, send)
        finally:
            if scope["type"] == "http" and scope["method"] == "POST":
                release_freed_memory()
