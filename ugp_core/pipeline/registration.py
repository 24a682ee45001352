"""The result of registering one source scan against one target scan."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Attempt:
    """One candidate of the fallback chain (ugp_core.pipeline.fallback): its estimator, its own
    calibrated confidence and ok, the milliseconds it took (estimate + refine + score), and its
    hypothesis (0: on all correspondences; k: the k-th alternative, see ChainStep)."""

    estimator: str
    confidence: float
    ok: bool
    time_ms: float
    hypothesis: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "estimator": self.estimator,
            "hypothesis": int(self.hypothesis),
            "confidence": float(self.confidence),
            "ok": bool(self.ok),
            "time_ms": float(self.time_ms),
        }


@dataclass(frozen=True)
class Registration:
    """transform: (4, 4) float64, maps source points into the target frame (target ~= T @ source).
    ok: confidence >= the model's calibrated threshold (see ugp_core.pipeline.confidence).
    confidence: float in [0, 1]. inliers: correspondences within the acceptance radius under
    the global estimate (before refinement; after it when the corridor search re-located it,
    see `corridor_shift`). num_correspondences: point correspondences fed to the estimator.
    timings_ms: stage -> milliseconds (see Registrar). estimator: "lgr", "ransac" or "sc2", the
    one whose answer this is; hypothesis: 0 when it ran on all correspondences, k for the k-th
    alternative of the fallback chain (on those outside the earlier candidates' inliers).
    attempts: the candidates tried, in order (one when the first answer
    was ok or the fallback chain is off; the returned one is among them).
    refined: ICP refinement was applied (it verified: the overlap fitness did not drop).
    fitness: share of the source's fine points within 0.6 m of a target point under `transform`.
    translation_conditioning: smallest / largest translational eigenvalue of the refinement's
    normal equations at `transform` (small: one direction, e.g. along a straight road, barely
    constrained), measured with refinement off too.
    alignment_sharpness: share of `fitness` lost when the aligned source is shifted 1 m along
    that weakest direction (near 0: the alignment is not locked along it, e.g. a road matched
    onto itself one stretch further on; can be slightly negative).
    facing_sharpness: the same shift's loss on the source surfaces facing that direction,
    measured when alignment_sharpness < 0.1, else None (ugp_core.pipeline.refine); the
    confidence gate reads it.
    corridor_shift: m by which the corridor search (ugp_core.matching.corridor_search) moved the
    refined alignment along that direction, 0.0 when it did not (or did not run).
    correspondences: (C, 6) float32 [source xyz, target xyz] when requested, else None.
    superpoint_matches: (P, 2) int64 [source, target] superpoint indices into the two encodings
    (the coarse matches the correspondences come from) when correspondences are requested, else
    None; evaluation computes PIR from them and the encodings' patches.
    """

    transform: np.ndarray
    ok: bool
    confidence: float
    inliers: int
    num_correspondences: int
    timings_ms: dict[str, float]
    estimator: str
    hypothesis: int = 0
    refined: bool = False
    fitness: float = 0.0
    translation_conditioning: float = 0.0
    alignment_sharpness: float = 0.0
    facing_sharpness: float | None = None
    corridor_shift: float = 0.0
    correspondences: np.ndarray | None = None
    superpoint_matches: np.ndarray | None = None
    attempts: tuple[Attempt, ...] = ()

    def to_dict(self, include_correspondences: bool = False) -> dict[str, Any]:
        """JSON-ready result object: transform (4x4 nested lists), ok, confidence, inliers,
        num_correspondences, estimator, hypothesis, attempts (list of {estimator, hypothesis,
        confidence, ok, time_ms}),
        refined, fitness, translation_conditioning, alignment_sharpness, facing_sharpness (null
        when not measured), corridor_shift,
        timings_ms;
        plus "correspondences" ((C, 6) nested lists) when asked and available."""
        result: dict[str, Any] = {
            "transform": np.asarray(self.transform, dtype=np.float64).tolist(),
            "ok": bool(self.ok),
            "confidence": float(self.confidence),
            "inliers": int(self.inliers),
            "num_correspondences": int(self.num_correspondences),
            "estimator": self.estimator,
            "hypothesis": int(self.hypothesis),
            "attempts": [attempt.to_dict() for attempt in self.attempts],
            "refined": bool(self.refined),
            "fitness": float(self.fitness),
            "translation_conditioning": float(self.translation_conditioning),
            "alignment_sharpness": float(self.alignment_sharpness),
            "facing_sharpness": None
            if self.facing_sharpness is None
            else float(self.facing_sharpness),
            "corridor_shift": float(self.corridor_shift),
            "timings_ms": {stage: float(ms) for stage, ms in self.timings_ms.items()},
        }
        if include_correspondences and self.correspondences is not None:
            result["correspondences"] = self.correspondences.astype(np.float64).tolist()
        return result
