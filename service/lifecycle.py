"""The app's state across its life: loading the model, the warm-up inference, readiness.

The model loads in a background thread after the server starts, so /healthz answers at once and
/readyz (and /register) answer 503 until the model is loaded and one registration has run (the
first onnxruntime run allocates its arenas; the warm-up pays that instead of the first client).
"""

from __future__ import annotations

import asyncio
import logging
from dataclasses import dataclass
from typing import Any

import anyio
import numpy as np

from service.body_budget import BodyBudget
from service.limiter import InferenceLimiter
from service.monitoring import ServiceMetrics
from service.registration import model_info
from service.settings import Settings
from ugp_core.pipeline.cache import EncodingCache
from ugp_core.pipeline.interfaces import ServableRegistrar

logger = logging.getLogger("ugp.service")


@dataclass(frozen=True)
class WarmupConfig:
    min_points: int = 4096  # enough for every pyramid stage of the real model to hold points
    extent_m: float = 40.0  # side of the synthetic square scene, about a 64-beam scan's dense core
    height_m: float = 3.0
    yaw_deg: float = 5.0  # the target is the source moved by a small, typical inter-scan motion
    shift_m: float = 1.0
    seed: int = 0


def synthetic_pair(num_points: int, config: WarmupConfig) -> tuple[np.ndarray, np.ndarray]:
    """A random box scene and a moved copy: source, target (num_points, 3) float32."""
    rng = np.random.default_rng(config.seed)
    half = config.extent_m / 2
    source = rng.uniform((-half, -half, 0.0), (half, half, config.height_m), size=(num_points, 3))
    yaw = np.deg2rad(config.yaw_deg)
    rotation = np.array(
        [[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]]
    )
    target = source @ rotation.T + np.array([config.shift_m, 0.0, 0.0])
    return source.astype(np.float32), target.astype(np.float32)


def warm_up(registrar: ServableRegistrar, config: WarmupConfig = WarmupConfig()) -> None:
    """Encode and match a synthetic pair once (outside the cache: it is nobody's scan)."""
    source, target = synthetic_pair(max(config.min_points, registrar.min_points), config)
    registrar.match(registrar.encode(source), registrar.encode(target))


def load_registrar(settings: Settings) -> ServableRegistrar:
    from ugp_core.pipeline import Registrar  # onnxruntime loads here, not at import of the app
    from ugp_core.pipeline.fallback import FallbackConfig

    return Registrar(
        model_path=settings.model_path,
        num_threads=settings.num_threads,
        max_superpoints=settings.max_superpoints,
        max_encoder_memory_bytes=int(settings.max_encoder_memory_mb * 1024 * 1024),
        fallback=FallbackConfig(
            budget_ms=settings.fallback_budget_ms, alternatives=settings.fallback_alternatives
        )
        if settings.fallback
        else None,
    )


@dataclass
class ServiceState:
    """Everything the routes need; `app.state.ugp`."""

    settings: Settings
    metrics: ServiceMetrics
    cache: EncodingCache[Any]
    registrar: ServableRegistrar | None = None
    limiter: InferenceLimiter | None = None
    parse_limiter: anyio.CapacityLimiter | None = None  # the bounded parse pool
    body_budget: BodyBudget | None = None
    ready: bool = False
    failed: bool = False  # loading or warm-up raised: the process cannot serve, /healthz says so
    detail: str = "loading model"

    async def start(self, registrar: ServableRegistrar | None) -> None:
        """Load (unless injected) and warm up in a thread; sets ready or failed."""
        try:
            self.registrar = (
                registrar
                if registrar is not None
                else await asyncio.to_thread(load_registrar, self.settings)
            )
            self.detail = "warming up"
            await asyncio.to_thread(warm_up, self.registrar)
        except Exception as exc:
            logger.exception("model load or warm-up failed")
            self.failed = True
            self.detail = f"model load or warm-up failed: {exc}"
            return
        self.ready = True
        self.detail = "ready"
        info = model_info(self.registrar.metadata)
        logger.info("model ready: %s %s", info.name, info.version)
