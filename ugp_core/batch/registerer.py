"""What batch jobs and evaluation use of a registrar, and how a worker builds one.

`Registerer` is the structural part of `ugp_core.pipeline.Registrar` that the batch and
evaluation code call (encode once, match many), so tests and other models can stand in for it.
`RegistrarSpec` is a small picklable recipe: a Ray actor or a subprocess rebuilds the same
registrar from it instead of receiving a loaded model.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np


class EncodingLike(Protocol):
    @property
    def nbytes(self) -> int: ...


class RegistrationLike(Protocol):
    """ugp_core.pipeline.Registration as seen by batch/eval."""

    transform: np.ndarray  # (4, 4) float64, maps source points into the target frame
    ok: bool
    confidence: float
    inliers: int
    num_correspondences: int
    timings_ms: dict[str, float]
    estimator: str
    correspondences: np.ndarray | None  # (C, 6) float32 [xs, ys, zs, xt, yt, zt] when requested


class Registerer(Protocol):
    def encode(self, points: np.ndarray) -> Any:
        """points: (N, 3) float32 -> an encoding with .nbytes."""
        ...

    def match(
        self, source: Any, target: Any, estimator: str = "lgr", return_correspondences: bool = False
    ) -> RegistrationLike: ...


@dataclass(frozen=True)
class RegistrarSpec:
    """How to build a registrar: `factory` ("package.module:callable", called with no arguments)
    when given, else `ugp_core.pipeline.Registrar(model_path, num_threads)` (model_path None: the
    bundled model). Paths must be readable wherever the spec is built (every Ray node)."""

    model_path: str | None = None
    num_threads: int | None = None
    factory: str | None = None

    def build(self) -> Registerer:
        if self.factory is not None:
            return resolve_factory(self.factory)()
        from ugp_core.pipeline import Registrar

        model_path = None if self.model_path is None else Path(self.model_path)
        return Registrar(model_path, num_threads=self.num_threads)


def resolve_factory(reference: str) -> Callable[[], Registerer]:
    """"package.module:callable" -> the callable. Raises ValueError for a malformed reference."""
    module_name, sep, attribute = reference.partition(":")
    if not sep or not module_name or not attribute:
        raise ValueError(f"registrar factory {reference!r}: expected 'package.module:callable'")
    target: Any = importlib.import_module(module_name)
    for part in attribute.split("."):
        target = getattr(target, part)
    if not callable(target):
        raise ValueError(f"registrar factory {reference!r} is not callable")
    return target
