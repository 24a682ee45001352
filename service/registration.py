"""One POST /register, end to end: admit, parse, validate, encode both scans via the cache, match.

The two encodings and the match run in one pool job, so a request holds one inference slot for
its whole computation. Stage latencies go to the metrics and to the response's timings_ms.
"""

from __future__ import annotations

import time
from concurrent.futures import wait
from dataclasses import dataclass
from typing import Any

import numpy as np
from starlette.requests import Request

from service.errors import ApiError, point_cloud_error
from service.limiter import InferenceLimiter
from service.limits import check_cloud, check_distinct
from service.monitoring import ServiceMetrics
from service.parsing import RegisterJob, read_register_request
from service.schemas import CacheInfo, ModelInfo, RegisterResponse
from ugp_core.pipeline.cache import EncodingCache, points_key
from ugp_core.pipeline.errors import InvalidPointCloud
from ugp_core.pipeline.interfaces import ServableRegistrar
from ugp_core.pipeline.registration import Registration

MS_PER_S = 1000.0


def model_info(metadata: dict[str, Any]) -> ModelInfo:
    """Name and version from the model metadata (keys name/version, or the ONNX export's
    model_name/model_version)."""
    name = metadata.get("name", metadata.get("model_name", "unknown"))
    version = metadata.get("version", metadata.get("model_version", "unknown"))
    return ModelInfo(name=str(name), version=str(version))


@dataclass
class _Computed:
    registration: Registration
    hits: dict[str, bool]
    timings_ms: dict[str, float]


class RegistrationService:
    def __init__(
        self,
        registrar: ServableRegistrar,
        cache: EncodingCache[Any],
        limiter: InferenceLimiter,
        metrics: ServiceMetrics,
        max_points: int,
    ) -> None:
        self._registrar = registrar
        self._cache = cache
        self._limiter = limiter
        self._metrics = metrics
        self._max_points = max_points

    async def register(self, request: Request) -> RegisterResponse:
        async with self._limiter.admit():
            start = time.perf_counter()
            job = await read_register_request(request)
            keys = self._validate(job)
            parse_s = time.perf_counter() - start
            self._metrics.observe_stage("parse", parse_s)
            computed, waited_s = await self._limiter.run(lambda: self._compute(job, keys))
            self._metrics.observe_stage("queue_wait", waited_s)
        timings = {
            "parse": parse_s * MS_PER_S,
            "queue_wait": waited_s * MS_PER_S,
            **computed.timings_ms,
        }
        timings["total"] = (time.perf_counter() - start) * MS_PER_S
        return self._response(job, computed, timings)

    def _validate(self, job: RegisterJob) -> dict[str, str]:
        """Check both clouds; returns part -> cache key."""
        clouds = {"source": job.source, "target": job.target}
        for part, points in clouds.items():
            check_cloud(points, job.field_of[part], self._registrar.min_points, self._max_points)
        keys = {part: points_key(points) for part, points in clouds.items()}
        check_distinct(keys["source"], keys["target"], job.field_of["target"])
        return keys

    def _compute(self, job: RegisterJob, keys: dict[str, str]) -> _Computed:
        """Runs in a pool thread; the target is encoded beside the source, on a companion thread."""
        timings: dict[str, float] = {}
        hits: dict[str, bool] = {}
        encodings: dict[str, Any] = {}

        def encode(part: str, points: np.ndarray) -> None:
            start = time.perf_counter()
            encodings[part], hits[part] = self._encode(points, keys[part], job.field_of[part])
            timings[f"encode_{part}"] = (time.perf_counter() - start) * MS_PER_S

        target = self._limiter.beside(lambda: encode("target", job.target))
        try:
            encode("source", job.source)
        except BaseException:
            # A bad source is the answer; the target's work must end before the slot frees.
            if not target.cancel():
                wait([target])
            raise
        target.result()
        start = time.perf_counter()
        registration = self._registrar.match(
            encodings["source"],
            encodings["target"],
            estimator=job.estimator,
            return_correspondences=job.return_correspondences,
        )
        match_s = time.perf_counter() - start
        self._metrics.observe_stage("match", match_s)
        for stage, ms in registration.timings_ms.items():
            self._metrics.observe_stage(f"match.{stage}", ms / MS_PER_S)
        timings["match"] = match_s * MS_PER_S
        timings.update(
            {f"match.{stage}": float(ms) for stage, ms in registration.timings_ms.items()}
        )
        return _Computed(registration, hits, timings)

    def _encode(self, points: np.ndarray, key: str, field: str) -> tuple[Any, bool]:
        """The scan's encoding from the cache, or computed (and timed as stage 'encode')."""

        def compute() -> Any:
            start = time.perf_counter()
            encoding = self._registrar.encode(points)
            self._metrics.observe_stage("encode", time.perf_counter() - start)
            return encoding

        try:
            return self._cache.get_or_compute(key, compute)
        except InvalidPointCloud as exc:
            # Refusals found while encoding (too small an extent to form the superpoint level, too
            # many superpoints) are properties of the input: the client's 422, not a 500.
            error = point_cloud_error(field, exc)
            raise ApiError(
                422, field, f"cannot be encoded: {error.problem}", error.allowed
            ) from None

    def _response(
        self, job: RegisterJob, computed: _Computed, timings_ms: dict[str, float]
    ) -> RegisterResponse:
        # The fields of `ugp register --json` (Registration.to_dict) plus the service's own; the
        # timings are the whole request's.
        payload = computed.registration.to_dict(include_correspondences=job.return_correspondences)
        transform = np.asarray(payload["transform"])
        payload |= {
            "rotation": transform[:3, :3].tolist(),
            "translation": transform[:3, 3].tolist(),
            "timings_ms": timings_ms,
            "model": model_info(self._registrar.metadata),
            "cache": CacheInfo(
                source_hit=computed.hits["source"], target_hit=computed.hits["target"]
            ),
        }
        return RegisterResponse.model_validate(payload)
