"""Service settings, read from the environment (prefix `UGP_`, e.g. `UGP_MAX_POINTS=200000`).

Defaults suit one replica on a small CPU box: one inference at a time using every core through
onnxruntime's intra-op threads, a short wait queue, and a quick 503 beyond it so that a load
balancer can send the client elsewhere.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field, SecretStr
from pydantic_settings import BaseSettings, SettingsConfigDict

from ugp_core.pipeline.cache import MIB
from ugp_core.pipeline.fallback import DEFAULT_ALTERNATIVES, DEFAULT_BUDGET_MS


class Settings(BaseSettings):
    # env_ignore_empty: `UGP_API_KEY=` (empty) means "no key", not "the empty key".
    model_config = SettingsConfigDict(
        env_prefix="UGP_",
        extra="ignore",
        frozen=True,
        env_ignore_empty=True,
        protected_namespaces=(),
    )

    model_path: Path | None = Field(
        default=None,
        description="ONNX model file; unset: the bundled model (ugp_core/assets/ugp_compact.onnx).",
    )
    num_threads: int | None = Field(
        default=None,
        ge=1,
        description=(
            "onnxruntime intra-op threads per inference; unset: onnxruntime's default (all cores)."
        ),
    )
    max_points: int = Field(default=500_000, ge=1, description="Most points accepted per cloud.")
    max_superpoints: int = Field(
        default=1024,
        ge=1,
        description="Most superpoints (occupied 4.8 m voxels) a cloud may form; the encoder's "
        "memory grows with their square (422 beyond).",
    )
    max_request_bytes: int = Field(
        default=64 * MIB,
        ge=1024,
        description="Largest request body, counted while it streams in (413 beyond).",
    )
    max_decoded_mb: float = Field(
        # 500k points of 64-byte records (an Ouster PCD has 48); the sequential LZF decoder takes
        # about 5 s for 32 MiB of the shortest back-references on a 2-core box.
        default=32.0,
        gt=0,
        description="Most MiB one uploaded file may declare its point data decodes to (binary "
        "records, decompressed PCD binary_compressed); checked from the header (422 beyond).",
    )
    body_read_timeout_s: float = Field(
        default=30.0,
        gt=0,
        description="Longest time a client may take to send its whole body (408 beyond); the "
        "body is read before the request is admitted, so slow clients hold no inference slot.",
    )
    max_body_bytes_in_flight: int = Field(
        default=256 * MIB,
        ge=1024,
        description="Most bytes of request bodies held at once, while they arrive and until "
        "their request ends (503 beyond); counts bytes, so stalled clients cost nothing.",
    )
    max_concurrent_parses: int = Field(
        # One: a JSON pair at UGP_MAX_POINTS takes ~0.4 GB to decode, beside one inference of up to
        # ~1.2 GB (measured, bench/soak_service.py); two parses at once took the soak to 2.9 GB.
        default=1,
        ge=1,
        description="Bodies parsed and decoded at the same time (a bounded pool beside the "
        "inference pool); others wait for a parse slot inside their admission.",
    )
    max_encoder_memory_mb: float = Field(
        # Both clouds of a request may encode at once: 2 x 768 MiB plus the idle process stays
        # under 2 GB (the estimate bounds the measured peak). Scans estimate 290-480 MiB (the
        # sample pair, simulated 64/128-beam); 768 MiB admits about 800 superpoints.
        default=768.0,
        gt=0,
        description="Most MiB the encoder may be estimated to need for one cloud (grows with the "
        "square of its superpoints, the neighbour entries of its widest pyramid stage and the "
        "points of its two finest stages); "
        "checked before the encoder runs (422 beyond).",
    )
    max_concurrent_inferences: int = Field(
        default=1,
        ge=1,
        description="Registrations computed at the same time (the inference pool size).",
    )
    max_queued_requests: int = Field(
        default=4,
        ge=0,
        description="Requests allowed to wait for a pool slot; more are refused at once with 503.",
    )
    queue_wait_limit_s: float = Field(
        default=5.0,
        gt=0,
        description="Longest wait for a pool slot before answering 503 with Retry-After.",
    )
    memory_release_idle_s: float = Field(
        default=1.0,
        ge=0,
        description="Seconds without a POST or inference running after which freed memory goes "
        "back to the OS (garbage collection, then malloc_trim); until then the next request "
        "reuses it. 0: release as soon as the service is idle.",
    )
    fallback: bool = Field(
        default=True,
        description="When the requested estimator's answer is not ok, try alternative "
        "hypotheses and the other estimators on the same matches and answer with the best "
        "verified one (response: estimator, hypothesis, attempts).",
    )
    fallback_alternatives: int = Field(
        default=DEFAULT_ALTERNATIVES,
        ge=0,
        le=8,
        description="RANSAC hypotheses the fallback chain tries right after the requested "
        "estimator, each on the correspondences outside every earlier attempt's inliers.",
    )
    fallback_budget_ms: float = Field(
        default=DEFAULT_BUDGET_MS,
        gt=0,
        description="Bound on the fallback chain's time per request in ms: a further estimator "
        "is tried only while the time used plus its predicted time fits.",
    )
    cache_memory_mb: float = Field(
        default=512.0,
        ge=0,
        description="Memory bound of the encoding cache in MiB (0 disables it).",
    )
    api_key: SecretStr | None = Field(
        default=None,
        description="When set, every route but /healthz and /readyz requires header X-API-Key.",
    )

    @property
    def cache_max_bytes(self) -> int:
        return int(self.cache_memory_mb * MIB)

    @property
    def max_decoded_bytes(self) -> int:
        return int(self.max_decoded_mb * MIB)
