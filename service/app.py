"""The app factory: `create_app(settings=None, registrar=None)`.

`uvicorn --factory service.app:create_app` (or `ugp serve`) builds it from UGP_* environment
settings and loads the bundled model; tests pass settings and a registrar directly.

Middleware, outermost first: metrics (counts every answer, including 413s), body size limit,
memory release once idle (service.memory).
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import anyio
from fastapi import FastAPI
from starlette.routing import Route

from service.body_budget import BodyBudget
from service.body_limit import BodySizeLimitMiddleware
from service.errors import install_error_handlers
from service.lifecycle import ServiceState
from service.limiter import InferenceLimiter
from service.memory import IdleRelease, ReleaseMemoryMiddleware
from service.monitoring import MetricsMiddleware, ServiceMetrics
from service.openapi import install_openapi
from service.parsing import ALLOWED_BY_FIELD
from service.routes import operations, page, preview, register
from service.settings import Settings
from ugp_core import __version__
from ugp_core.pipeline.cache import EncodingCache
from ugp_core.pipeline.interfaces import EncodingLike, ServableRegistrar

DESCRIPTION = (
    "Registers two outdoor LiDAR scans and returns the rigid transform between them (UGP, CVPR "
    "2025: KPConv-FPN + BEV + progressive self-attention, onnxruntime on the CPU). Every error "
    "answers "
    '`{"error": {"field", "problem", "allowed"}}`.'
)


def create_app(
    settings: Settings | None = None, registrar: ServableRegistrar | None = None
) -> FastAPI:
    """settings: None reads UGP_* from the environment. registrar: None loads
    Registrar(settings.model_path)."""
    settings = settings or Settings()
    cache_: EncodingCache[EncodingLike] = EncodingCache(settings.cache_max_bytes)
    metrics = ServiceMetrics(cache_.stats)
    state = ServiceState(settings=settings, metrics=metrics, cache=cache_)
    idle_release = IdleRelease(settings.memory_release_idle_s)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        state.limiter = InferenceLimiter(
            settings.max_concurrent_inferences,
            settings.max_queued_requests,
            settings.queue_wait_limit_s,
            metrics,
            idle_release,
        )
        state.parse_limiter = anyio.CapacityLimiter(settings.max_concurrent_parses)
        state.body_budget = BodyBudget(settings.max_body_bytes_in_flight, metrics)
        loading = asyncio.create_task(state.start(registrar))
        try:
            yield
        finally:
            loading.cancel()
            state.limiter.close()

    app = FastAPI(
        title="UGP registration service",
        version=__version__,
        description=DESCRIPTION,
        lifespan=lifespan,
    )
    app.state.ugp = state
    app.state.metrics = metrics
    install_error_handlers(app, ALLOWED_BY_FIELD)
    routers = (
        operations.public,
        operations.protected,
        register.router,
        preview.router,
        page.router,
    )
    for router in routers:
        app.include_router(router)
    install_openapi(app)

    # Route templates for the metrics' route label (all our paths are literal, no parameters).
    known_paths = frozenset(
        [route.path for router in routers for route in router.routes if isinstance(route, Route)]
        + [url for url in (app.openapi_url, app.docs_url, app.redoc_url) if url]
    )
    app.add_middleware(ReleaseMemoryMiddleware, idle_release=idle_release)
    app.add_middleware(BodySizeLimitMiddleware, max_body_bytes=settings.max_request_bytes)
    app.add_middleware(MetricsMiddleware, metrics=metrics, known_paths=known_paths)
    return app
