"""The unit of every registration dataset: two scans and the ground truth between them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RegistrationPair:
    """source: (N, 3) float32, target: (M, 3) float32, each in its own sensor frame;
    transform: (4, 4) float64 with target ~= transform @ source (homogeneous);
    distance: metres between the two sensor positions."""

    source: np.ndarray
    target: np.ndarray
    transform: np.ndarray
    sequence: str
    source_index: int
    target_index: int
    distance: float
