"""Prometheus metrics of one app instance (its own registry: several apps can live in one process).

Request counts by route and status, request latency by route, latency by pipeline stage, requests
in flight, inference pool occupancy, overload refusals, unhandled errors, and the encoding
cache's counters (read from the cache at scrape time).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.registry import Collector
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from ugp_core.pipeline.cache import CacheStats

# Seconds; spans a cached match (tens of ms) to a cold 64-beam pair on 2 cores (about a second) and
# queueing.
LATENCY_BUCKETS_S = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0)
UNMATCHED_ROUTE = (
    "unmatched"  # one label for every unknown path, so scanners cannot blow up cardinality
)
# The method label comes from this closed set too: a client can send any token as the method.
KNOWN_METHODS = frozenset({"GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"})
OTHER_METHOD = "other"


class _CacheCollector(Collector):
    def __init__(self, read_stats: Callable[[], CacheStats]) -> None:
        self._read_stats = read_stats

    def collect(self) -> Iterable[Metric]:
        stats = self._read_stats()
        yield CounterMetricFamily(
            "ugp_encoding_cache_hits", "Encodings served from the cache.", value=stats.hits
        )
        yield CounterMetricFamily(
            "ugp_encoding_cache_misses", "Encodings computed (cache misses).", value=stats.misses
        )
        yield CounterMetricFamily(
            "ugp_encoding_cache_evictions", "Encodings evicted.", value=stats.evictions
        )
        yield GaugeMetricFamily(
            "ugp_encoding_cache_entries", "Encodings stored.", value=stats.entries
        )
        yield GaugeMetricFamily(
            "ugp_encoding_cache_bytes", "Bytes of stored encodings.", value=stats.bytes
        )
        yield GaugeMetricFamily(
            "ugp_encoding_cache_max_bytes", "Cache memory bound.", value=stats.max_bytes
        )


class ServiceMetrics:
    """The app's metrics; `read_cache_stats` is called at each scrape."""

    def __init__(self, read_cache_stats: Callable[[], CacheStats]) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        self.requests = Counter(
            "ugp_http_requests",
            "HTTP requests by route and status.",
            ["route", "method", "status"],
            registry=self.registry,
        )
        self.request_seconds = Histogram(
            "ugp_http_request_duration_seconds",
            "HTTP request latency by route.",
            ["route"],
            buckets=LATENCY_BUCKETS_S,
            registry=self.registry,
        )
        self.stage_seconds = Histogram(
            "ugp_stage_duration_seconds",
            "Latency of each registration stage.",
            ["stage"],
            buckets=LATENCY_BUCKETS_S,
            registry=self.registry,
        )
        self.in_flight = Gauge(
            "ugp_http_requests_in_flight", "HTTP requests being served.", registry=self.registry
        )
        self.inferences_running = Gauge(
            "ugp_inferences_running",
            "Registrations being computed in the pool.",
            registry=self.registry,
        )
        self.requests_admitted = Gauge(
            "ugp_inference_requests_admitted",
            "Registration requests admitted (waiting or running).",
            registry=self.registry,
        )
        self.overload_refusals = Counter(
            "ugp_overload_refusals",
            "Requests refused with 503 because the pool was busy.",
            ["reason"],
            registry=self.registry,
        )
        self.unhandled_errors = Counter(
            "ugp_unhandled_errors",
            "Requests that reached the catch-all 500 handler.",
            registry=self.registry,
        )
        self.registry.register(_CacheCollector(read_cache_stats))

    def observe_stage(self, stage: str, seconds: float) -> None:
        self.stage_seconds.labels(stage=stage).observe(seconds)

    def exposition(self) -> bytes:
        """The metrics in Prometheus text format."""
        return generate_latest(self.registry)


class MetricsMiddleware:
    """ASGI middleware: counts every HTTP request by route template and status, times it, tracks
    in-flight."""

    def __init__(self, app: ASGIApp, metrics: ServiceMetrics, known_paths: frozenset[str]) -> None:
        self.app = app
        self.metrics = metrics
        self.known_paths = known_paths

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        status = 500  # what the client gets if the app fails before answering
        start = time.perf_counter()

        async def record_status(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
            await send(message)

        self.metrics.in_flight.inc()
        try:
            await self.app(scope, receive, record_status)
        finally:
            self.metrics.in_flight.dec()
            route = self._route_label(scope)
            self.metrics.requests.labels(
                route=route, method=_method_label(scope), status=str(status)
            ).inc()
            self.metrics.request_seconds.labels(route=route).observe(time.perf_counter() - start)

    def _route_label(self, scope: Scope) -> str:
        path = scope["path"]
        return path if path in self.known_paths else UNMATCHED_ROUTE


def _method_label(scope: Scope) -> str:
    method = scope["method"]
    return method if method in KNOWN_METHODS else OTHER_METHOD
