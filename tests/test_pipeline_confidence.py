"""ugp_core.pipeline.confidence: features, the logistic model, its fit and the threshold choice."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from ugp_core.geometry import apply_transform, make_transform, random_rotation
from ugp_core.pipeline.confidence import (
    CORRESPONDENCE_FEATURES,
    FEATURE_NAMES,
    UNCALIBRATED_PRIOR,
    ConfidenceModel,
    choose_threshold,
    confidence_features,
    fit_logistic,
    superpoint_consistency,
)

seeds = st.integers(0, 2**31 - 1)


@settings(max_examples=30, deadline=None)
@given(seeds)
def test_superpoint_consistency_counts_matches_within_radius(seed):
    rng = np.random.default_rng(seed)
    src = rng.uniform(-50, 50, (40, 3)).astype(np.float32)
    transform = make_transform(random_rotation(rng), rng.uniform(-10, 10, 3))
    tgt = apply_transform(src, transform).astype(np.float64)
    moved = rng.random(40) < 0.4  # these matches are displaced far beyond the radius
    tgt[moved] += 20.0
    assert superpoint_consistency(src, tgt, transform, radius=4.8) == pytest.approx(
        1 - moved.mean()
    )
    assert superpoint_consistency(src[:0], tgt[:0], transform, 4.8) == 0.0


def test_confidence_features_order_and_zero_correspondences():
    np.testing.assert_allclose(
        confidence_features(9, 30, 0.5, 0.4, 0.2, 0.1), [np.log(10), 0.3, 0.5, 0.4, 0.2, 0.1]
    )
    np.testing.assert_allclose(confidence_features(0, 0, 0.0, 0.0, 0.0, 0.0), np.zeros(6))
    assert FEATURE_NAMES[: len(CORRESPONDENCE_FEATURES)] == CORRESPONDENCE_FEATURES


@settings(max_examples=30, deadline=None)
@given(st.floats(-1e4, 1e4), st.lists(st.floats(-1e3, 1e3), min_size=6, max_size=6), seeds)
def test_confidence_is_a_probability_even_for_extreme_logits(intercept, weights, seed):
    model = ConfidenceModel(intercept, tuple(weights), 0.5, True, "test", FEATURE_NAMES)
    features = np.random.default_rng(seed).uniform(0, 10, 6)
    assert 0.0 <= model.confidence(features) <= 1.0


@settings(max_examples=40, deadline=None)
@given(st.floats(-2.0, 1.0), st.floats(0.01, 0.5))
def test_the_facing_gate_caps_confidence_below_the_threshold(facing, gate):
    """Below the gate an answer is never ok and its confidence falls with its facing sharpness;
    at or above it, or when it was not measured (locked overall), the logistic model alone
    decides, whatever alignment_sharpness the features hold."""
    ungated = ConfidenceModel(8.0, (1.0,), 0.6, True, "test", ("log_inliers",))
    gated = ConfidenceModel(8.0, (1.0,), 0.6, True, "test", ("log_inliers",), gate)
    features = np.array([5.0, 0.3, 0.5, 0.5, 0.3, 0.0])
    assert gated.confidence(features, None) == ungated.confidence(features) > 0.99
    assert ungated.confidence(features, facing) == ungated.confidence(features)
    if facing >= gate:
        assert gated.confidence(features, facing) == ungated.confidence(features)
    else:
        assert gated.confidence(features, facing) < gated.threshold
        assert gated.confidence(features, facing) == pytest.approx(0.6 * max(facing, 0) / gate)


def test_a_model_reads_only_its_own_features():
    """A three-feature model (calibrated before verification existed) ignores the other two; a
    model of the conditioning alone follows it."""
    features = np.array([np.log1p(40), 0.3, 0.5, 0.6, 0.1, 0.2])
    changed = features.copy()
    changed[3:] = [0.0, 0.9, 0.0]
    legacy = UNCALIBRATED_PRIOR
    assert legacy.features == CORRESPONDENCE_FEATURES
    assert legacy.confidence(features) == legacy.confidence(changed)
    corridor = ConfidenceModel(-2.0, (10.0,), 0.5, True, "test", ("translation_conditioning",))
    assert corridor.confidence(changed) > 0.5 > corridor.confidence(features)


def test_prior_increases_with_every_feature():
    base = np.array([np.log1p(30), 0.3, 0.3, 0.5, 0.5, 0.2])
    for i in range(3):
        higher = base.copy()
        higher[i] += 0.5
        assert UNCALIBRATED_PRIOR.confidence(higher) > UNCALIBRATED_PRIOR.confidence(base)
    assert not UNCALIBRATED_PRIOR.calibrated


def test_confidence_model_round_trips_and_rejects_other_features():
    model = ConfidenceModel(-3.0, (1.0, 2.0, 3.0), 0.7, True, "fit on 70 pairs")
    assert ConfidenceModel.from_dict(model.to_dict()) == model
    weights = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    verified = ConfidenceModel(-3.0, weights, 0.7, True, "fit", FEATURE_NAMES, 0.04)
    assert ConfidenceModel.from_dict(verified.to_dict()) == verified
    for bad in (
        model.to_dict() | {"features": ["inliers"]},  # unknown feature
        model.to_dict() | {"features": list(FEATURE_NAMES)},  # 3 weights for 5 features
        model.to_dict() | {"features": []},
        model.to_dict() | {"min_facing_sharpness": 0.0},  # a gate must lie in (0, 1)
        model.to_dict() | {"min_alignment_sharpness": 0.05},  # the earlier gate: recalibrate
    ):
        with pytest.raises(ValueError):
            ConfidenceModel.from_dict(bad)


def _labelled_by(rng, intercept, weights, count=400):
    """(count, 3) features (one in [0, 6], two in [0, 1]), their true logit and labels drawn from
    the logistic model intercept + features . weights."""
    features = np.column_stack(
        [rng.uniform(0, 6, count), rng.uniform(0, 1, count), rng.uniform(0, 1, count)]
    )
    true_logit = intercept + features @ np.array(weights, dtype=float)
    return features, true_logit, rng.random(count) < 1 / (1 + np.exp(-true_logit))


@settings(max_examples=15, deadline=None)
@given(seeds)
def test_fit_logistic_recovers_the_ranking_of_a_known_model(seed):
    rng = np.random.default_rng(seed)
    features, true_logit, labels = _labelled_by(rng, -6, (1.2, 2, 3))
    intercept, weights = fit_logistic(features, labels)
    assert all(w > 0 for w in weights)
    fitted = intercept + features @ np.array(weights)
    # Same ordering as the true model on most pairs of samples.
    i, j = rng.integers(0, 400, (2, 2000))
    agree = np.sign(fitted[i] - fitted[j]) == np.sign(true_logit[i] - true_logit[j])
    assert agree.mean() > 0.9


@settings(max_examples=15, deadline=None)
@given(seeds)
def test_a_feature_that_would_take_a_negative_weight_gets_zero_and_the_rest_their_optimum(seed):
    # The label falls with the second feature: an unconstrained fit weights it negatively.
    features, _, labels = _labelled_by(np.random.default_rng(seed), -4, (1.2, -3, 2))
    intercept, weights = fit_logistic(features, labels)
    assert weights[1] == 0.0 and weights[0] > 0 and weights[2] > 0
    # Held at 0, the feature is as good as absent: the other weights are the optimum without it.
    alone_intercept, alone_weights = fit_logistic(features[:, [0, 2]], labels)
    np.testing.assert_allclose([weights[0], weights[2]], alone_weights, rtol=1e-6)
    assert intercept == pytest.approx(alone_intercept, rel=1e-6, abs=1e-9)


def test_fit_logistic_stays_finite_on_separable_data_and_needs_both_classes():
    features = np.array([[0.0, 0.0, 0.0], [1.0, 0.1, 0.1], [5.0, 0.8, 0.9], [6.0, 0.9, 0.95]])
    labels = np.array([False, False, True, True])
    intercept, weights = fit_logistic(features, labels)
    model = ConfidenceModel(intercept, weights, 0.5, True, "")
    assert np.isfinite(intercept) and np.isfinite(weights).all()
    assert [model.confidence(f) > 0.5 for f in features] == labels.tolist()
    with pytest.raises(ValueError):
        fit_logistic(features, np.ones(4, bool))


@settings(max_examples=50, deadline=None)
@given(seeds, st.integers(1, 80), st.integers(0, 40))
def test_threshold_keeps_target_recall_of_positives(seed, num_positive, num_negative):
    rng = np.random.default_rng(seed)
    confidences = np.concatenate([rng.beta(5, 2, num_positive), rng.beta(2, 5, num_negative)])
    labels = np.arange(len(confidences)) < num_positive
    threshold = choose_threshold(confidences, labels, target_recall=0.95)
    assert np.mean(confidences[labels] >= threshold) >= 0.95
    # No larger threshold satisfies the constraint while rejecting more negatives.
    kept_positive = np.sort(confidences[labels])[int(np.floor(0.05 * num_positive))]
    assert threshold <= kept_positive
    assert np.all(confidences[~labels & (confidences >= kept_positive)] >= threshold)


@settings(max_examples=50, deadline=None)
@given(seeds, st.integers(1, 80), st.integers(1, 40))
def test_threshold_cuts_the_gap_when_no_negative_reaches_the_recall_point(
    seed, num_positive, num_negative
):
    rng = np.random.default_rng(seed)
    # Separated: negatives in [0, 0.4), positives in [0.5, 1) but for a few stragglers below.
    positives = rng.uniform(0.5, 1.0, num_positive)
    positives[: num_positive // 25] = rng.uniform(0.0, 0.4, num_positive // 25)
    negatives = rng.uniform(0.0, 0.4, num_negative)
    confidences = np.concatenate([positives, negatives])
    labels = np.arange(len(confidences)) < num_positive
    kept_positive = np.sort(positives)[int(np.floor(0.05 * num_positive))]
    threshold = choose_threshold(confidences, labels, target_recall=0.95)
    assume(negatives.max() < kept_positive)  # not a straggler at the recall point
    lowest_above = positives[positives > negatives.max()].min()
    assert negatives.max() < threshold < lowest_above
    assert threshold == pytest.approx((negatives.max() + lowest_above) / 2.0)
    assert np.all(positives[positives > negatives.max()] >= threshold)
