"""A bound on request-body bytes held before and during admission (503 beyond).

Bodies are received before a request is admitted (so a stalled upload holds no inference slot);
this budget keeps the bodies being received or served from adding up without bound. It counts
bytes, not connections: a client that sent headers and one byte and stalled costs one byte, so
stalled clients cannot lock anyone out, while a flood of large uploads is refused once their
bytes pass the budget.
"""

from __future__ import annotations

from service.limiter import Overloaded
from service.monitoring import ServiceMetrics

# A refused upload can retry as soon as another body has been parsed: about a second.
RETRY_AFTER_S = 1


class BodyBudget:
    """Bytes of bodies held at once; touched only on the event loop thread."""

    def __init__(self, max_bytes: int, metrics: ServiceMetrics) -> None:
        self._max_bytes = max_bytes
        self._held = 0
        self._metrics = metrics

    def take(self, size: int) -> None:
        """Hold ``size`` more bytes, or raise Overloaded (503) if that passes the budget."""
        if self._held + size > self._max_bytes:
            self._metrics.overload_refusals.labels(reason="body_bytes").inc()
            raise Overloaded("body_bytes", RETRY_AFTER_S)
        self._held += size

    def give_back(self, size: int) -> None:
        self._held -= size
