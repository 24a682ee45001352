"""What `Registration.confidence` and `Registration.ok` mean, and how they are calibrated.

Six registration-quality features are computed after the transform is estimated and refined:
    log_inliers             log(1 + I): I = point correspondences within the acceptance radius
                            (0.6 m) under the final transform
    inlier_ratio            I / C, C = all point correspondences given to the estimator
    superpoint_consistency  share of the coarse superpoint matches (top-k of coarse matching)
                            whose superpoints land within one coarse voxel (4.8 m) of each other
                            under the final transform: a check independent of the fine matches
                            the estimator itself selected
    overlap_fitness         share of the source's fine points within the finest refinement
                            radius (0.6 m) of a target point: the clouds themselves, not the
                            correspondences (ugp_core.pipeline.refine)
    translation_conditioning  smallest / largest translational eigenvalue of point-to-plane ICP's
                            normal equations at the transform: near 0 on a straight road, where
                            the translation along it rests on a few poles (a corridor)
    alignment_sharpness     share of the overlap fitness lost by shifting the aligned source 1 m
                            along that weakest direction: a locked alignment loses much, the road
                            matched onto itself one stretch on barely any
A wrong transform can gather inliers by chance inside one patch, but it rarely makes the global
coarse matches agree too; a non-overlapping pair has few of either. A road matched onto itself
one stretch further on agrees in all of those but the last two.

The facing-sharpness gate: an answer not locked overall (alignment_sharpness below
CORRIDOR_TRIGGER of ugp_core.pipeline.refine, which then measures `facing_sharpness`) whose
facing sharpness is below `min_facing_sharpness` has its confidence capped below the threshold
(in proportion to it), so it is never ok, however convincing its correspondences: the source's
surfaces that face the least constrained direction are not at their best fit, so nothing in the
clouds pins the alignment along it. It is a requirement, not a fit: on simulated scans the
network's correspondences are right where the road runs on (so a fitted gate would sit low), on
real ones they match the road onto itself, and MIN_FACING_SHARPNESS is set between the two.

A model uses a subset of the features (`ConfidenceModel.features`): models calibrated before the
verification features existed keep their three, and calibration keeps the subset that
cross-validates best.

confidence = sigmoid(intercept + weights . features) is a logistic model of
P(registration is correct | features), "correct" being RRE < 5 deg and RTE < 2 m (the RR
criterion). It is fitted by `export/calibrate_confidence.py` on validation pairs (correct and
wrong registrations) plus non-overlapping pairs (impossible by construction), and that script also
picks `threshold`: ok = confidence >= threshold keeps >= 95 % of the correct registrations on the
calibration set while rejecting as many wrong ones as possible. The fitted parameters are stored in
the ONNX metadata (key "confidence", one entry per estimator).

Re-located answers (the corridor search moved them, `corridor_shift` != 0) have a model of their
own, stored under the key RELOCATED. The search moves an answer away from where the
correspondences put it, so on the real drives where it is needed the correspondences support the
start, not the moved alignment (MulRan: 10 of the 11 right moved answers had 2-50 inliers, the
unmoved right ones 74-571), while on simulated scans they support the truth. That model therefore
sees only what the clouds say (RELOCATED_FEATURES), and is fitted on re-located answers of
simulated pairs: searches started from the true transform shifted along its least constrained
direction (the road matched onto itself, as real failures are) and from the answers of
non-overlapping pairs (export/calibration_samples.py). A model without one scores re-located
answers with the estimator's.

A model without calibration uses UNCALIBRATED_PRIOR (`calibrated: false` in the metadata): a
monotone but untested guess, so neither confidence nor ok of such a model mean a probability.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

FEATURE_NAMES = (
    "log_inliers",
    "inlier_ratio",
    "superpoint_consistency",
    "overlap_fitness",
    "translation_conditioning",
    "alignment_sharpness",
)
CORRESPONDENCE_FEATURES = FEATURE_NAMES[:3]  # what models calibrated before verification use
RELOCATED = "relocated"  # the confidence key of re-located answers (see the module)
RELOCATED_FEATURES = ("overlap_fitness", "translation_conditioning", "alignment_sharpness")
TARGET_RECALL = 0.95  # share of correct registrations that must come out ok on calibration data
# Loose answers (alignment_sharpness < 0.1) of RANSAC before the corridor search,
# bench/bench_facing_sharpness.py: real OS1-64 keyframes (MulRan Riverside02, the validation
# drive, 20 pairs each at 10 / 20 m) matched onto themselves along the road: facing sharpness
# -0.080..0.128, all 20 of them (the 20 right answers are all locked overall); the synthetic
# validation mix (every sensor, 5-40 m, 60 pairs): right 0.040..0.771, 1 of 15 below 0.2; wrong
# -0.300..0.254, 7 of 8 below.
MIN_FACING_SHARPNESS = 0.2
_L2_PENALTY = 1e-2  # ridge on standardised weights: keeps the fit finite on separable data
_NEWTON_STEPS = 50


def superpoint_consistency(
    src_superpoints: np.ndarray, tgt_superpoints: np.ndarray, transform: np.ndarray, radius: float
) -> float:
    """Share of superpoint matches (src_superpoints[i] <-> tgt_superpoints[i], both (P, 3)) with
    ||T src - tgt|| < radius under transform (4, 4); 0.0 when P == 0."""
    if len(src_superpoints) == 0:
        return 0.0
    transform = np.asarray(transform, dtype=np.float64)
    moved = np.asarray(src_superpoints, np.float64) @ transform[:3, :3].T + transform[:3, 3]
    distances = np.linalg.norm(moved - np.asarray(tgt_superpoints, np.float64), axis=1)
    return float(np.mean(distances < radius))


def confidence_features(
    inliers: int,
    num_correspondences: int,
    consistency: float,
    fitness: float,
    conditioning: float,
    sharpness: float,
) -> np.ndarray:
    """(6,) float64 feature vector in FEATURE_NAMES order."""
    ratio = inliers / num_correspondences if num_correspondences > 0 else 0.0
    return np.array(
        [math.log1p(inliers), ratio, consistency, fitness, conditioning, sharpness],
        dtype=np.float64,
    )


def feature_columns(names: tuple[str, ...]) -> np.ndarray:
    """Indices of `names` in FEATURE_NAMES; ValueError naming the unknown ones."""
    unknown = [n for n in names if n not in FEATURE_NAMES]
    if unknown or not names:
        raise ValueError(
            f"confidence features {list(names)}: need a non-empty subset of {list(FEATURE_NAMES)}"
        )
    return np.array([FEATURE_NAMES.index(n) for n in names])


@dataclass(frozen=True)
class ConfidenceModel:
    """confidence = sigmoid(intercept + weights . features[self.features]);
    ok = confidence >= threshold."""

    intercept: float
    weights: tuple[float, ...]  # one per entry of `features`
    threshold: float
    calibrated: bool
    provenance: str  # how the parameters were obtained (data set, pair counts, separation)
    features: tuple[str, ...] = CORRESPONDENCE_FEATURES
    min_facing_sharpness: float | None = None  # the gate (see the module); None: no gate

    def __post_init__(self) -> None:
        feature_columns(self.features)
        if self.min_facing_sharpness is not None and not 0 < self.min_facing_sharpness < 1:
            raise ValueError(
                f"min_facing_sharpness {self.min_facing_sharpness}: must lie in (0, 1)"
            )
        if len(self.weights) != len(self.features):
            raise ValueError(
                f"confidence weights {list(self.weights)}, expected one per feature "
                f"{list(self.features)}"
            )

    def confidence(self, features: np.ndarray, facing_sharpness: float | None = None) -> float:
        """features (6,) float in FEATURE_NAMES order -> confidence in [0, 1]; facing_sharpness:
        the answer's (Refinement.facing_sharpness), None when it is locked overall (no gate)."""
        features = np.asarray(features, np.float64)
        logit = self.intercept + float(
            np.dot(self.weights, features[feature_columns(self.features)])
        )
        probability = float(0.5 * (1.0 + math.tanh(0.5 * logit)))  # sigmoid without exp overflow
        gate = self.min_facing_sharpness
        if gate is None or facing_sharpness is None or facing_sharpness >= gate:
            return probability
        return min(probability, self.threshold * max(facing_sharpness, 0.0) / gate)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready parameters; min_facing_sharpness only when there is a gate."""
        gate = (
            {}
            if self.min_facing_sharpness is None
            else {"min_facing_sharpness": self.min_facing_sharpness}
        )
        return gate | {
            "features": list(self.features),
            "intercept": self.intercept,
            "weights": list(self.weights),
            "threshold": self.threshold,
            "calibrated": self.calibrated,
            "provenance": self.provenance,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ConfidenceModel:
        """Inverse of to_dict; ValueError for unknown features, a weight count mismatch or a model
        calibrated with the earlier gate on alignment_sharpness."""
        if "min_alignment_sharpness" in data:
            raise ValueError(
                "confidence calibrated with the earlier alignment-sharpness gate: re-run "
                "export/calibrate_confidence.py on this model"
            )
        return cls(
            intercept=float(data["intercept"]),
            weights=tuple(float(w) for w in data["weights"]),
            threshold=float(data["threshold"]),
            calibrated=bool(data["calibrated"]),
            provenance=str(data["provenance"]),
            features=tuple(str(n) for n in data.get("features", ())),
            min_facing_sharpness=None
            if data.get("min_facing_sharpness") is None
            else float(data["min_facing_sharpness"]),
        )


# Not fitted to anything: ~50 % at 30 inliers, a 30 % inlier ratio and 30 % consistent superpoint
# matches, increasing in each feature. Replaced by calibrate_confidence.py for a trained model.
UNCALIBRATED_PRIOR = ConfidenceModel(
    intercept=-(math.log1p(30) + 2.0 * 0.3 + 4.0 * 0.3),
    weights=(1.0, 2.0, 4.0),
    threshold=0.5,
    calibrated=False,
    provenance="uncalibrated prior (run export/calibrate_confidence.py on a trained model)",
)


def fit_logistic(features: np.ndarray, labels: np.ndarray) -> tuple[float, tuple[float, ...]]:
    """Ridge-regularised logistic regression with non-negative weights, by active-set Newton.

    Every confidence feature is built so that more means a likelier correct registration (more
    and more consistent inliers, more overlap, a better-conditioned and sharper alignment). An
    unconstrained fit on correlated features can still give one of them a negative weight (the
    stage-6 RANSAC fit weighted overlap fitness -2.8 next to the inlier terms), and then a worse
    overlap raises the confidence of an answer the calibration never saw: a wrong alternative
    hypothesis of a real pair (BALM, 88 deg off, overlap 0.17) came out above a right one
    (overlap 0.28). So weights are held at >= 0: a weight that would go negative is fixed at 0,
    and freed again where the gradient asks it to grow.

    features: (P, F) float, labels: (P,) bool (True = correct registration), both classes present.
    Features are standardised for the fit and the coefficients mapped back to raw units.
    Returns (intercept, weights (F,), each >= 0).
    """
    x = np.asarray(features, dtype=np.float64)
    y = np.asarray(labels, dtype=np.float64)
    if not (0 < y.sum() < len(y)):
        raise ValueError("calibration needs both correct and wrong registrations")
    mean, std = x.mean(axis=0), x.std(axis=0)
    std = np.where(std > 0, std, 1.0)  # a constant feature gets weight 0 from the ridge
    design = np.hstack([np.ones((len(x), 1)), (x - mean) / std])
    penalty = np.diag([0.0] + [_L2_PENALTY * len(x)] * x.shape[1])  # intercept unpenalised
    beta = np.zeros(design.shape[1])
    held = np.zeros(design.shape[1], bool)  # weights fixed at 0 (never the intercept)

    def gradient_and_hessian() -> tuple[np.ndarray, np.ndarray]:
        p = 0.5 * (1.0 + np.tanh(0.5 * design @ beta))
        gradient = design.T @ (p - y) + penalty @ beta
        return gradient, (design * (p * (1 - p))[:, None]).T @ design + penalty

    for _ in range(x.shape[1] + 1):  # each round frees at least one held weight, or ends
        for _ in range(_NEWTON_STEPS):
            gradient, hessian = gradient_and_hessian()
            free = ~held
            step = np.linalg.solve(hessian[np.ix_(free, free)], gradient[free])
            beta[free] -= step
            crossed = free & (beta < 0)
            crossed[0] = False
            beta[crossed] = 0.0
            held |= crossed
            if not crossed.any() and np.abs(step).max() < 1e-10:
                break
        gradient, _ = gradient_and_hessian()
        # A held weight stays at 0 only while the loss would rise as it grows.
        freed = held & (gradient < -1e-9)
        if not freed.any():
            break
        held &= ~freed
    weights = beta[1:] / std
    intercept = beta[0] - float(np.dot(weights, mean))
    return float(intercept), tuple(float(w) for w in weights)


def choose_threshold(
    confidences: np.ndarray, labels: np.ndarray, target_recall: float = TARGET_RECALL
) -> float:
    """The ok threshold (ok = confidence >= t) of calibration samples.

    Where negatives reach the target_recall point of the positives (the largest threshold keeping
    >= target_recall of them ok), that point moved down halfway towards the highest negative below
    it, for margin on unseen pairs. Where every negative sits below that point, the middle of the
    gap between the highest negative and the lowest positive above it: the recall point would
    refuse positives that no negative comes near, so the margin is half the gap on either side.

    confidences: (P,) float, labels: (P,) bool with at least one positive."""
    confidences = np.asarray(confidences, dtype=np.float64)
    labels = np.asarray(labels, dtype=bool)
    positives = np.sort(confidences[labels])
    allowed_misses = int(math.floor((1.0 - target_recall) * len(positives)))
    threshold = positives[allowed_misses]
    negatives = confidences[~labels]
    if negatives.size and negatives.max() < threshold:
        highest = negatives.max()
        return float((highest + positives[positives > highest].min()) / 2.0)
    below = negatives[negatives < threshold]
    return float((threshold + below.max()) / 2.0) if below.size else float(threshold)
