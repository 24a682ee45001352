"""The fallback chain: when the requested estimator's answer is not ok, try other hypotheses on the
same correspondences and return the best verified candidate.

The steps, in order: the requested estimator on all correspondences; then `alternatives` RANSAC
hypotheses, each on the correspondences outside the inlier sets of every earlier candidate; then
the other estimators on all correspondences. The alternatives come first because the commonest
confident failure on real roads is a road matched onto itself, mostly with the scans held in
place: the correspondences hold that self-similar alignment and, often beside it, a smaller set
supporting the true one (real OS1-64 keyframes, MulRan, 10 m apart: in 2 of the 6 failures the
true alignment was the second or third hypothesis), while another estimator on the same
correspondences finds the same majority again. The chain's answer, when it is not locked along
the road, is then searched along it once (ugp_core.pipeline.refine.relocate_along_road).

Every candidate is estimated, refined and scored by the Registrar exactly as a single answer is
(its estimator's calibrated confidence model), so candidates compare by their calibrated
confidence: an ok candidate ends the chain and wins; otherwise the highest confidence wins. The
encodings and the coarse-to-fine matching are shared: only estimation, refinement and scoring
are repeated.

The chain's time is bounded by `budget_ms`: the first attempt always runs; a further one starts
only while the time used so far plus its predicted time fits in the budget. The prediction scales
the attempts so far by ATTEMPT_COST (an estimator's attempt time relative to RANSAC's) and is never
below the longest attempt so far. A Python estimator cannot be stopped midway, so the chain
overruns the budget only by what an attempt takes beyond its prediction.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass

from ugp_core.config import ESTIMATORS
from ugp_core.pipeline.registration import Attempt, Registration

# After the requested estimator: RANSAC and SC2 are the most robust with the shipped model
# (mRR 96.1 % each on the hdl64 test worlds, models/MODEL_CARD.md), LGR last (79.5 %).
FALLBACK_ESTIMATORS = ("ransac", "sc2", "lgr")
ALTERNATIVE_ESTIMATOR = "ransac"  # finds a consistent minority among many outliers
DEFAULT_ALTERNATIVES = 2
# One attempt (estimate + refine + score) on the bundled sample pair, 2-core box beside a training
# run: RANSAC 230 ms, SC2 483 ms, LGR 266 ms. The budget is a guard against a pathological pair or
# host, not a working limit: where it cuts a chain short, the answer depends on the host's load.
# At 1.5 s it did so in 16 of the 29 chains of the MulRan validation drive at 10-20 m (`ugp eval`
# beside a training run, chains of 0.98-1.41 s stopped before their last step); at 3 s in 1 of 30
# there, the longest chain 1.65 s (1.88 s on the 12-pair run).
DEFAULT_BUDGET_MS = 3000.0
# Attempt time relative to RANSAC's on the same pair, on a loaded 2-core box: the bundled sample
# pair and the 15 non-overlapping pairs of two bench/bench_fallback.py runs that ran all three: SC2
# 1.6-3.7x (median 2.5) and LGR 0.5-4.9x (median 2.9; slow where nothing overlaps, 1.15x on the
# sample pair). Estimators not listed count as 1.
ATTEMPT_COST = {"ransac": 1.0, "sc2": 2.5, "lgr": 2.5}


@dataclass(frozen=True)
class ChainStep:
    """One candidate to try: `estimator` on all correspondences (hypothesis 0), or the
    hypothesis-th alternative, on the correspondences outside every earlier candidate's inliers."""

    estimator: str
    hypothesis: int = 0


@dataclass(frozen=True)
class FallbackConfig:
    """estimators: tried in this order after the requested one (which is always first) and its
    alternatives; alternatives: RANSAC hypotheses on the correspondences left by the earlier
    candidates' inliers, tried right after the requested estimator; budget_ms: bound on the
    chain's total time (see the module docstring)."""

    estimators: tuple[str, ...] = FALLBACK_ESTIMATORS
    budget_ms: float = DEFAULT_BUDGET_MS
    alternatives: int = DEFAULT_ALTERNATIVES

    def __post_init__(self) -> None:
        unknown = [e for e in self.estimators if e not in ESTIMATORS]
        if unknown:
            raise ValueError(f"unknown fallback estimators {unknown}; allowed: {list(ESTIMATORS)}")
        if not self.budget_ms > 0:
            raise ValueError(f"fallback budget_ms must be > 0, got {self.budget_ms}")
        if self.alternatives < 0:
            raise ValueError(f"fallback alternatives must be >= 0, got {self.alternatives}")

    def order(self, requested: str) -> tuple[ChainStep, ...]:
        """The steps to try: `requested`, the alternatives, then the other estimators."""
        alternatives = tuple(
            ChainStep(ALTERNATIVE_ESTIMATOR, k) for k in range(1, self.alternatives + 1)
        )
        others = tuple(ChainStep(e) for e in self.estimators if e != requested)
        return (ChainStep(requested),) + alternatives + others


DEFAULT_FALLBACK = FallbackConfig()


def run_chain(
    steps: tuple[ChainStep, ...], attempt: Callable[[ChainStep], Registration], budget_ms: float
) -> Registration:
    """Call attempt(step) in order until one is ok or the budget is spent; returns the best
    candidate (ok first, then the highest confidence) with `attempts` listing every try."""
    start = time.perf_counter()
    attempts: list[Attempt] = []
    best: Registration | None = None
    longest_ms = ransac_ms = 0.0  # ransac_ms: the largest attempt time in RANSAC units so far
    for step in steps:
        cost = ATTEMPT_COST.get(step.estimator, 1.0)
        used_ms = 1e3 * (time.perf_counter() - start)
        predicted_ms = max(longest_ms, ransac_ms * cost)
        if attempts and used_ms + predicted_ms > budget_ms:
            break
        attempt_start = time.perf_counter()
        candidate = attempt(step)
        elapsed_ms = 1e3 * (time.perf_counter() - attempt_start)
        longest_ms = max(longest_ms, elapsed_ms)
        ransac_ms = max(ransac_ms, elapsed_ms / cost)
        attempts.append(
            Attempt(step.estimator, candidate.confidence, candidate.ok, elapsed_ms, step.hypothesis)
        )
        if best is None or (candidate.ok, candidate.confidence) > (best.ok, best.confidence):
            best = candidate
        if candidate.ok:
            break
    if best is None:
        raise ValueError("the fallback chain needs at least one step")
    return dataclasses.replace(best, attempts=tuple(attempts))
