"""Fitting the confidence model on labelled calibration samples (export/calibrate_confidence.py).

Both feature sets of FEATURE_SETS are fitted (ugp_core.pipeline.confidence: logistic model, then
the threshold for TARGET_RECALL of the correct answers that pass the facing-sharpness gate) and
NUM_FOLDS-fold cross-validated; the set whose held-out folds flag the fewest wrong / impossible
answers ok (then the most correct ones) is kept.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from export.calibration_samples import Samples
from ugp_core.pipeline.confidence import (
    CORRESPONDENCE_FEATURES,
    FEATURE_NAMES,
    MIN_FACING_SHARPNESS,
    RELOCATED,
    RELOCATED_FEATURES,
    ConfidenceModel,
    choose_threshold,
    feature_columns,
    fit_logistic,
)

NUM_FOLDS = 5
FEATURE_SETS = {"correspondences": CORRESPONDENCE_FEATURES, "verified": FEATURE_NAMES}


def auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Probability that a correct registration scores above a wrong one (ties count half)."""
    positive, negative = scores[labels], scores[~labels]
    if not (len(positive) and len(negative)):
        return float("nan")
    greater = (positive[:, None] > negative[None, :]).mean()
    ties = (positive[:, None] == negative[None, :]).mean()
    return float(greater + 0.5 * ties)


def rates(confidences: np.ndarray, kinds: list[str], threshold: float) -> dict[str, float]:
    """Share of each kind that comes out ok (ok = confidence >= threshold)."""
    kinds_array = np.array(kinds)
    return {
        k: float(np.mean(confidences[kinds_array == k] >= threshold))
        for k in ("correct", "wrong", "impossible")
        if np.any(kinds_array == k)
    }


def confidences_of(model: ConfidenceModel, features: np.ndarray, facing: np.ndarray) -> np.ndarray:
    """(P,) confidences of features (P, 6) with facing sharpness (P,) (NaN: not measured)."""
    return np.array(
        [
            model.confidence(f, None if np.isnan(s) else float(s))
            for f, s in zip(features, facing, strict=True)
        ]
    )


def fit(
    features: np.ndarray,
    labels: np.ndarray,
    facing: np.ndarray,
    names: tuple[str, ...],
    gate: float = MIN_FACING_SHARPNESS,
) -> ConfidenceModel:
    """The model of feature set `names` fitted on features (P, 6) in FEATURE_NAMES order and
    labels (P,) bool: the logistic weights, then the threshold for TARGET_RECALL of the correct
    samples that pass the facing-sharpness gate `gate` (facing (P,), NaN where not measured,
    passes; no provenance)."""
    intercept, weights = fit_logistic(features[:, feature_columns(names)], labels)
    ungated = ConfidenceModel(intercept, weights, 0.5, True, "", names)
    confidences = confidences_of(ungated, features, facing)
    passing = ~(facing < gate)
    if not passing[labels].any():
        raise SystemExit(f"no correct calibration registration passes the facing gate {gate}")
    threshold = choose_threshold(confidences[passing], labels[passing])
    return ConfidenceModel(intercept, weights, threshold, True, "", names, gate)


def cross_validated_ok(
    features: np.ndarray,
    labels: np.ndarray,
    facing: np.ndarray,
    names: tuple[str, ...],
    seed: int = 0,
) -> np.ndarray:
    """ok flag of every sample from a model fitted without it (NUM_FOLDS folds, stratified)."""
    rng = np.random.default_rng(seed)
    folds = np.empty(len(labels), int)
    for value in (True, False):
        members = rng.permutation(np.flatnonzero(labels == value))
        folds[members] = np.arange(len(members)) % NUM_FOLDS
    ok = np.zeros(len(labels), bool)
    for fold in range(NUM_FOLDS):
        train = folds != fold
        model = fit(features[train], labels[train], facing[train], names)
        ok[~train] = confidences_of(model, features[~train], facing[~train]) >= model.threshold
    return ok


def print_rates(title: str, shares: dict[str, float], counts: dict[str, int]) -> None:
    """One line: the ok share of each kind, with its count."""
    parts = [f"{k} ok {100 * v:.0f} % of {counts[k]}" for k, v in shares.items()]
    print(f"{title}: " + ", ".join(parts))


def _cross_validated_rates(
    samples: Samples, counts: dict[str, int], names: tuple[str, ...]
) -> dict[str, float]:
    cv_ok = cross_validated_ok(
        np.array(samples.features), samples.labels, np.array(samples.facing), names
    )
    kinds_array = np.array(samples.kinds)
    return {k: float(cv_ok[kinds_array == k].mean()) for k in counts if counts[k]}


def _choose_feature_set(samples: Samples, counts: dict[str, int]) -> str:
    """Name of the FEATURE_SETS entry with the lowest cross-validated ok share of the wrong and
    impossible registrations (ties: the higher ok share of the correct ones, then fewer
    features); printing each set's rates."""
    scores = {}
    for name, names in FEATURE_SETS.items():
        cv = _cross_validated_rates(samples, counts, names)
        print_rates(f"{NUM_FOLDS}-fold cross-validated, {name} features", cv, counts)
        negatives = ("wrong", "impossible")
        false_ok = sum(cv.get(k, 0.0) * counts[k] for k in negatives) / max(
            sum(counts[k] for k in negatives), 1
        )
        scores[name] = (false_ok, -cv.get("correct", 0.0), len(names))
    return min(scores, key=lambda name: scores[name])


def calibrate(
    samples: Samples, counts: dict[str, int], source: str, feature_set: str | None = None
) -> ConfidenceModel:
    """Fit the confidence model on the samples, printing in-sample and cross-validated rates;
    source names the calibration data in the provenance; feature_set: a FEATURE_SETS key (None:
    chosen by cross-validation when both classes have NUM_FOLDS samples, else all features;
    RELOCATED: the re-located answers' RELOCATED_FEATURES)."""
    labels = samples.labels
    if not (0 < labels.sum() < len(labels)):
        raise SystemExit("calibration needs both correct and wrong/impossible registrations")
    can_cross_validate = min(labels.sum(), (~labels).sum()) >= NUM_FOLDS
    if feature_set is None:
        feature_set = _choose_feature_set(samples, counts) if can_cross_validate else "verified"
    names = RELOCATED_FEATURES if feature_set == RELOCATED else FEATURE_SETS[feature_set]
    features, facing = np.array(samples.features), np.array(samples.facing)
    model = fit(features, labels, facing, names)
    confidences = confidences_of(model, features, facing)
    separation = auc(confidences, labels)
    in_sample = rates(confidences, samples.kinds, model.threshold)
    refused = float(np.mean(facing[labels] < MIN_FACING_SHARPNESS))
    gate_text = (
        f"facing-sharpness gate {MIN_FACING_SHARPNESS:g} "
        f"(refuses {100 * refused:.1f} % of the correct)"
    )
    print_rates(
        f"fit ({feature_set} features, {gate_text}): AUC {separation:.3f}, "
        f"threshold {model.threshold:.3f}, in-sample",
        in_sample,
        counts,
    )
    print(
        "weights: "
        + ", ".join(f"{n} {w:+.3f}" for n, w in zip(names, model.weights, strict=True))
        + f", intercept {model.intercept:+.3f}"
    )
    provenance = (
        f"export/calibrate_confidence.py on {source}: "
        f"{counts['correct']} correct, {counts['wrong']} wrong, "
        f"{counts['impossible']} non-overlapping; {feature_set} features, {gate_text}; "
        f"AUC {separation:.3f}; "
        f"in-sample ok rates {json.dumps({k: round(v, 3) for k, v in in_sample.items()})}"
    )
    return dataclasses.replace(model, provenance=provenance)
