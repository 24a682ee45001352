"""export/calibrate_confidence.py: the feature set is chosen by cross-validation, and the stored
model reads the features it was fitted on."""

from __future__ import annotations

import numpy as np
import pytest

from export.calibration_samples import Samples, load_samples, save_samples
from export.confidence_fit import calibrate, confidences_of
from ugp_core.pipeline.confidence import (
    CORRESPONDENCE_FEATURES,
    FEATURE_NAMES,
    MIN_FACING_SHARPNESS,
    RELOCATED,
    RELOCATED_FEATURES,
    TARGET_RECALL,
    ConfidenceModel,
)


def _samples(conditioning_separates: bool, seed: int = 0) -> tuple[Samples, dict[str, int]]:
    """60 correct, 30 wrong, 20 impossible registrations. The correspondence features separate the
    impossible ones only; the wrong ones look correct there (a road matched onto itself) and
    differ only in conditioning when `conditioning_separates`. Every answer is locked overall
    (facing sharpness not measured, so none meets the gate)."""
    rng = np.random.default_rng(seed)
    kinds = ["correct"] * 60 + ["wrong"] * 30 + ["impossible"] * 20
    rows = []
    for kind in kinds:
        convincing = kind != "impossible"
        log_inliers = rng.normal(5.0 if convincing else 2.0, 0.4)
        ratio = rng.normal(0.3 if convincing else 0.05, 0.05)
        consistency = rng.normal(0.6 if convincing else 0.1, 0.08)
        fitness = rng.normal(0.5 if convincing else 0.1, 0.05)
        weak = kind == "wrong" and conditioning_separates
        conditioning = rng.normal(0.08 if weak else 0.45, 0.04)
        sharpness = rng.uniform(0.1, 0.3)
        rows.append(np.array([log_inliers, ratio, consistency, fitness, conditioning, sharpness]))
    counts = {k: kinds.count(k) for k in ("correct", "wrong", "impossible")}
    nan = [float("nan")] * len(kinds)
    return Samples(rows, kinds, [0.0] * len(kinds), [0] * len(kinds), nan), counts


def _ok_share(model: ConfidenceModel, samples: Samples, kind: str) -> float:
    confidences = confidences_of(model, np.array(samples.features), np.array(samples.facing))
    return float(np.mean(confidences[np.array(samples.kinds) == kind] >= model.threshold))


def test_calibration_keeps_the_conditioning_when_it_separates_corridor_answers():
    samples, counts = _samples(conditioning_separates=True)
    model = calibrate(samples, counts, "test")
    assert model.features == FEATURE_NAMES
    assert _ok_share(model, samples, "wrong") <= 0.05
    assert _ok_share(model, samples, "correct") >= 0.95
    weights = dict(zip(model.features, model.weights, strict=True))
    assert weights["translation_conditioning"] > 0  # better conditioned, more confident
    assert ConfidenceModel.from_dict(model.to_dict()) == model
    assert model.min_facing_sharpness == MIN_FACING_SHARPNESS


def test_the_facing_gate_refuses_unpinned_answers_however_convincing():
    """Wrong answers identical to correct ones but loose, with a facing sharpness near 0: the
    gate refuses them; loose correct ones pinned by their facing surfaces (and the locked ones,
    not measured) pass, and the threshold keeps TARGET_RECALL of the correct ones."""
    samples, counts = _samples(conditioning_separates=False, seed=1)
    rng = np.random.default_rng(1)
    for k, kind in enumerate(samples.kinds):
        if kind == "wrong":
            samples.features[k][5] = rng.uniform(-0.05, 0.05)
            samples.facing[k] = rng.uniform(-0.2, 0.15)
        elif kind == "correct" and k % 3 == 0:
            samples.features[k][5] = rng.uniform(0.0, 0.1)
            samples.facing[k] = rng.uniform(0.25, 0.8)
    model = calibrate(samples, counts, "test")
    assert _ok_share(model, samples, "wrong") == 0.0
    assert _ok_share(model, samples, "correct") >= TARGET_RECALL
    assert "facing-sharpness gate 0.2 (refuses 0.0 % of the correct)" in model.provenance


def test_calibration_can_be_told_its_feature_set():
    samples, counts = _samples(conditioning_separates=True)
    model = calibrate(samples, counts, "test", feature_set="correspondences")
    assert model.features == CORRESPONDENCE_FEATURES and len(model.weights) == 3
    assert _ok_share(model, samples, "wrong") > 0.5  # blind to the corridor answers
    assert "correspondences features" in model.provenance


def test_samples_round_trip_through_an_npz(tmp_path):
    samples, _ = _samples(conditioning_separates=True)
    samples.hypotheses[:5] = [1, 2, 1, 2, 1]
    save_samples(tmp_path / "samples.npz", {"ransac": samples}, "synthetic/val (5-40 m)")
    by_estimator, source = load_samples(tmp_path / "samples.npz", ("ransac",))
    (loaded,) = by_estimator.values()
    assert source == "synthetic/val (5-40 m)"  # a refit's provenance names the pairs, not --data
    np.testing.assert_array_equal(np.array(loaded.features), np.array(samples.features))
    assert (loaded.kinds, loaded.hypotheses) == (samples.kinds, samples.hypotheses)
    np.testing.assert_array_equal(loaded.facing, samples.facing)  # NaN where not measured
    with pytest.raises(SystemExit, match="no samples for"):
        load_samples(tmp_path / "samples.npz", ("lgr",))


def test_relocated_answers_get_a_model_of_the_verification_features_alone():
    """The re-located model ignores the correspondences: here they would say every wrong answer is
    right (a road matched onto itself), but only the conditioning tells them apart."""
    samples, counts = _samples(conditioning_separates=True)
    model = calibrate(samples, counts, "test", RELOCATED)
    assert model.features == RELOCATED_FEATURES
    assert _ok_share(model, samples, "correct") >= TARGET_RECALL
    assert _ok_share(model, samples, "wrong") < 0.1


def test_relocated_samples_round_trip_beside_the_estimators(tmp_path):
    samples, _ = _samples(conditioning_separates=True)
    relocated, _ = _samples(conditioning_separates=False, seed=1)
    save_samples(tmp_path / "samples.npz", {"ransac": samples, RELOCATED: relocated}, "test")
    loaded, _ = load_samples(tmp_path / "samples.npz", ("ransac",))
    assert list(loaded) == ["ransac", RELOCATED]
    np.testing.assert_array_equal(
        np.array(loaded[RELOCATED].features), np.array(relocated.features)
    )
