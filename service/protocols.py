"""What the service uses of `ugp_core.pipeline.Registrar` (structural types, so tests can inject fakes)."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np


class EncodingLike(Protocol):
    """One scan's encoding, independent of its partner (the model has no cross-attention)."""

    @property
    def nbytes(self) -> int: ...


class RegistrationLike(Protocol):
    """The result of matching two encodings."""

    @property
    def transform(self) -> np.ndarray: ...  # (4, 4) float64, maps source points into the target frame

    @property
    def ok(self) -> bool: ...

    @property
    def confidence(self) -> float: ...  # in [0, 1]

    @property
    def inliers(self) -> int: ...

    @property
    def num_correspondences(self) -> int: ...

    @property
    def timings_ms(self) -> dict[str, float]: ...

    @property
    def estimator(self) -> str: ...

    @property
    def correspondences(self) -> np.ndarray | None: ...  # (C, 6) float32: source xyz, target xyz


class RegistrarLike(Protocol):
    """Loads a model, encodes scans, matches encodings."""

    @property
    def metadata(self) -> dict[str, Any]: ...  # model name, version, config, training data, ...

    @property
    def min_points(self) -> int: ...  # fewest points per cloud the pipeline accepts

    def encode(self, points: np.ndarray) -> EncodingLike:
        """points: (N, 3) float32."""
        ...

    # source/target are encodings returned by this registrar's own encode(); typed Any because
    # each registrar accepts only its own encoding type.
    def match(
        self,
        source: Any,
        target: Any,
        estimator: str = "lgr",
        return_correspondences: bool = False,
    ) -> RegistrationLike: ...
