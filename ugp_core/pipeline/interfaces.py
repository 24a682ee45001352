"""What batch jobs, evaluation and the service use of a registrar, as structural types, so tests,
benchmark peers and other models can stand in for `ugp_core.pipeline.Registrar`.

Every stand-in returns the plain `Registration` dataclass from match(), so the result's fields
are defined once (ugp_core.pipeline.registration). numpy only: no onnxruntime, no torch.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from ugp_core.config import DEFAULT_ESTIMATOR
from ugp_core.pipeline.registration import Registration


class EncodingLike(Protocol):
    """One scan's encoding, independent of its partner (the model has no cross-attention)."""

    @property
    def nbytes(self) -> int: ...


class ScanMatcher(Protocol):
    """Encode once, match many: what batch jobs and evaluation call."""

    def encode(self, points: np.ndarray) -> EncodingLike:
        """points: (N, 3) float32."""
        ...

    # source/target are encodings returned by this registrar's own encode(); typed Any because
    # each registrar accepts only its own encoding type.
    def match(
        self,
        source: Any,
        target: Any,
        estimator: str = DEFAULT_ESTIMATOR,
        return_correspondences: bool = False,
        refine: bool = True,
        fallback: bool = True,
    ) -> Registration: ...

    # refine: the final ICP stage where a registrar has one; fallback: the other estimators when
    # the answer is not ok, where a registrar has them (ugp_core.pipeline.fallback)


class ServableRegistrar(ScanMatcher, Protocol):
    """A ScanMatcher that also describes its model: what the service needs."""

    @property
    def metadata(self) -> dict[str, Any]: ...  # model name, version, config, training data, ...

    @property
    def min_points(self) -> int: ...  # fewest points per cloud the pipeline accepts
