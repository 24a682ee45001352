"""Register pairs on a Ray cluster: a pool of actors, each holding one registrar and its cache.

The pending pairs are cut into contiguous runs ("chunks") of the manifest; an actor registers a
whole chunk, so consecutive pairs sharing a scan hit that actor's encoding cache and only the
first scan of a chunk may be encoded twice (once more than in-process, per chunk). Chunks go to
whichever actor is idle; their records come back in manifest order (ray.util.ActorPool.map), so
the results file is the same as in-process.

Every node needs the scans and the model at the same paths (a shared file system), and the same
Python environment with ugp installed. `ray` is the optional extra `ugp[ray]`.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

from ugp_core.batch.in_process import DEFAULT_CACHE_MB, InProcessBackend
from ugp_core.batch.manifest import PairSpec
from ugp_core.batch.registrar_spec import RegistrarSpec
from ugp_core.config import DEFAULT_ESTIMATOR

DEFAULT_CHUNK_PAIRS = 32


@dataclass(frozen=True)
class RayConfig:
    address: str | None = None  # None: start a local Ray instance (or join RAY_ADDRESS)
    actors: int = 2
    cpus_per_actor: float = 1.0
    chunk_pairs: int = DEFAULT_CHUNK_PAIRS
    cache_mb: float = DEFAULT_CACHE_MB


def contiguous_chunks(pairs: list[PairSpec], chunk_pairs: int) -> list[list[PairSpec]]:
    """pairs cut in order into runs of at most chunk_pairs (the last may be shorter)."""
    if chunk_pairs < 1:
        raise ValueError(f"chunk_pairs must be >= 1, got {chunk_pairs}")
    return [pairs[start : start + chunk_pairs] for start in range(0, len(pairs), chunk_pairs)]


class RegistrarActor:
    """One registrar and encoding cache per actor process (wrapped by ray.remote at run time)."""

    def __init__(self, spec: RegistrarSpec, estimator: str, cache_mb: float, name: str) -> None:
        self.backend = InProcessBackend(
            spec.build(), estimator=estimator, cache_mb=cache_mb, worker=name
        )

    def register_chunk(self, pairs: list[PairSpec]) -> list[dict[str, Any]]:
        return [self.backend.register(pair) for pair in pairs]

    def encode_calls(self) -> int:
        """Encodings this actor computed (cache misses)."""
        return self.backend.cache.stats().misses


class RayBackend:
    def __init__(
        self, spec: RegistrarSpec, config: RayConfig, estimator: str = DEFAULT_ESTIMATOR
    ) -> None:
        self.spec = spec
        self.config = config
        self.estimator = estimator
        self.actor_encode_calls: list[int] = []  # per actor, filled when a run ends

    def records(self, pairs: Iterable[PairSpec]) -> Iterator[dict[str, Any]]:
        import ray
        from ray.util import ActorPool

        if not ray.is_initialized():
            # Workers inherit this process's environment (PYTHONPATH included) on a local instance.
            ray.init(address=self.config.address, include_dashboard=False)
        remote_actor = ray.remote(num_cpus=self.config.cpus_per_actor)(RegistrarActor)
        # Ray types ray.remote(...)(cls) as a union that hides the methods' `.remote`.
        actors: list[Any] = [
            remote_actor.remote(
                self.spec, self.estimator, self.config.cache_mb, f"ray-actor-{index}"
            )
            for index in range(self.config.actors)
        ]
        try:
            pool = ActorPool(actors)
            chunks = contiguous_chunks(list(pairs), self.config.chunk_pairs)
            for chunk_records in pool.map(
                lambda actor, chunk: actor.register_chunk.remote(chunk), chunks
            ):
                yield from chunk_records
            self.actor_encode_calls = ray.get([actor.encode_calls.remote() for actor in actors])
        finally:
            for actor in actors:
                ray.kill(actor)
