"""The fallback chain (ugp_core.pipeline.fallback): its order, stop rules and budget with scripted
attempts; the real Registrar with the bundled model on the sample pair, its first answer forced
not ok; the fields in the service's JSON and the settings that configure it."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from helpers.ci_guard import skip_outside_ci
from helpers.fake_registrar import FakeEncoding, FakeRegistrar
from helpers.live_service import json_body, make_pair, wait_ready
from service.app import create_app
from service.lifecycle import load_registrar
from service.settings import Settings
from ugp_core.assets import bundled_model_path, sample_pair
from ugp_core.io import read_points
from ugp_core.pipeline.fallback import ChainStep, FallbackConfig, run_chain
from ugp_core.pipeline.registration import Registration

ALL_ESTIMATORS = ("ransac", "sc2", "lgr")
ALL_STEPS = tuple(ChainStep(e) for e in ALL_ESTIMATORS)


def answer(step: ChainStep, confidence: float, ok: bool) -> Registration:
    return Registration(
        transform=np.eye(4),
        ok=ok,
        confidence=confidence,
        inliers=0,
        num_correspondences=0,
        timings_ms={},
        estimator=step.estimator,
        hypothesis=step.hypothesis,
    )


class Script:
    """attempt(step) -> the scripted answer of that estimator; records the estimators called."""

    def __init__(self, answers: dict[str, tuple[float, bool]], delay_s: float = 0.0) -> None:
        self.answers = answers
        self.delay_s = delay_s
        self.calls: list[str] = []

    def __call__(self, step: ChainStep) -> Registration:
        self.calls.append(step.estimator)
        time.sleep(self.delay_s)
        return answer(step, *self.answers[step.estimator])


def test_an_ok_first_answer_ends_the_chain_with_one_attempt():
    script = Script({"ransac": (0.9, True), "sc2": (0.99, True), "lgr": (0.99, True)})
    result = run_chain(ALL_STEPS, script, budget_ms=10_000.0)
    assert script.calls == ["ransac"]
    assert result.estimator == "ransac" and result.ok
    assert [(a.estimator, a.confidence, a.ok) for a in result.attempts] == [("ransac", 0.9, True)]


def test_a_not_ok_first_answer_tries_on_until_one_is_ok():
    script = Script({"ransac": (0.3, False), "sc2": (0.8, True), "lgr": (0.99, True)})
    result = run_chain(ALL_STEPS, script, budget_ms=10_000.0)
    assert script.calls == ["ransac", "sc2"]
    assert result.estimator == "sc2" and result.ok and result.confidence == 0.8
    assert [(a.estimator, a.ok) for a in result.attempts] == [("ransac", False), ("sc2", True)]
    assert all(a.time_ms >= 0.0 for a in result.attempts)


def test_without_an_ok_answer_the_most_confident_one_is_returned():
    script = Script({"ransac": (0.3, False), "sc2": (0.45, False), "lgr": (0.2, False)})
    result = run_chain(ALL_STEPS, script, budget_ms=10_000.0)
    assert script.calls == list(ALL_ESTIMATORS)
    assert result.estimator == "sc2" and not result.ok and result.confidence == 0.45
    assert [a.estimator for a in result.attempts] == list(ALL_ESTIMATORS)


def test_an_ok_answer_wins_over_a_more_confident_one_that_is_not():
    # Each estimator has its own calibrated threshold, so ok does not follow confidence alone.
    script = Script({"ransac": (0.6, False), "sc2": (0.55, True), "lgr": (0.99, True)})
    result = run_chain(ALL_STEPS, script, budget_ms=10_000.0)
    assert result.estimator == "sc2" and result.ok


def test_an_ok_alternative_answers_with_its_hypothesis_number():
    steps = FallbackConfig().order("ransac")
    answers = {(0, "ransac"): (0.7, False), (1, "ransac"): (0.6, False), (2, "ransac"): (0.9, True)}
    result = run_chain(
        steps, lambda step: answer(step, *answers[step.hypothesis, step.estimator]), 1e4
    )
    assert result.ok and (result.estimator, result.hypothesis) == ("ransac", 2)
    assert [a.hypothesis for a in result.attempts] == [0, 1, 2]
    assert result.to_dict()["attempts"][2]["hypothesis"] == 2


def test_the_budget_stops_the_chain_before_an_attempt_that_would_not_fit():
    slow = Script({e: (0.1, False) for e in ALL_ESTIMATORS}, delay_s=0.06)
    result = run_chain(ALL_STEPS, slow, budget_ms=100.0)  # 60 ms used + 60 ms > 100 ms
    assert slow.calls == ["ransac"] and len(result.attempts) == 1
    roomy = Script({e: (0.1, False) for e in ALL_ESTIMATORS}, delay_s=0.06)
    assert len(run_chain(ALL_STEPS, roomy, budget_ms=10_000.0).attempts) == 3


def test_the_budget_counts_a_slower_estimator_at_its_relative_cost():
    # RANSAC's 30 ms predict SC2 at ATTEMPT_COST["sc2"] x 30 = 75 ms: 30 + 75 > 80 ms, so SC2 is
    # not started (the longest attempt alone, 30 ms, would have predicted 60 ms and started it).
    script = Script({e: (0.1, False) for e in ALL_ESTIMATORS}, delay_s=0.03)
    result = run_chain(ALL_STEPS, script, budget_ms=80.0)
    assert script.calls == ["ransac"] and len(result.attempts) == 1


def test_the_requested_estimator_comes_first_then_alternatives_and_config_is_checked():
    def names(steps):
        return [(s.estimator, s.hypothesis) for s in steps]

    config = FallbackConfig()
    assert names(config.order("lgr")) == [
        ("lgr", 0),
        ("ransac", 1),
        ("ransac", 2),
        ("ransac", 0),
        ("sc2", 0),
    ]
    assert names(config.order("ransac")) == [
        ("ransac", 0),
        ("ransac", 1),
        ("ransac", 2),
        ("sc2", 0),
        ("lgr", 0),
    ]
    only_sc2 = FallbackConfig(estimators=("sc2",), alternatives=0)
    assert names(only_sc2.order("lgr")) == [("lgr", 0), ("sc2", 0)]
    with pytest.raises(ValueError, match="unknown fallback estimators"):
        FallbackConfig(estimators=("icp",))
    with pytest.raises(ValueError, match="budget_ms"):
        FallbackConfig(budget_ms=0.0)
    with pytest.raises(ValueError, match="alternatives"):
        FallbackConfig(alternatives=-1)


# The real pipeline: bundled model, sample pair (two OS1-64 scans 10 m apart), one encode each.

MODEL_PATH = bundled_model_path()


@pytest.fixture(scope="module")
def registrar():
    if not MODEL_PATH.exists():
        skip_outside_ci(f"needs the committed model {MODEL_PATH}")
    from ugp_core.pipeline import Registrar

    # An ample budget: these tests are about the chain's choices (its budget is tested above), and
    # a loaded machine must not cut the chain short.
    return Registrar(num_threads=1, fallback=FallbackConfig(budget_ms=60_000.0))


@pytest.fixture(scope="module")
def encodings(registrar):
    pair = sample_pair()
    return registrar.encode(read_points(pair.source)), registrar.encode(read_points(pair.target))


@pytest.fixture
def ransac_never_ok(registrar, monkeypatch):
    """RANSAC's calibrated threshold raised above any confidence: its answers are never ok."""
    calibrated = registrar.confidence_model

    def confidence_model(estimator="ransac"):
        model = calibrated(estimator)
        return dataclasses.replace(model, threshold=1.1) if estimator == "ransac" else model

    monkeypatch.setattr(registrar, "confidence_model", confidence_model)


def test_registrar_answers_an_ok_pair_with_its_first_estimator(registrar, encodings):
    result = registrar.match(*encodings)
    assert result.ok and result.estimator == "ransac"
    assert [(a.estimator, a.ok) for a in result.attempts] == [("ransac", True)]
    assert result.attempts[0].confidence == result.confidence


def test_registrar_falls_back_when_the_first_answer_is_not_ok(
    registrar, encodings, ransac_never_ok
):
    result = registrar.match(*encodings)
    tried = [(a.estimator, a.hypothesis) for a in result.attempts]
    assert tried == [("ransac", 0), ("ransac", 1), ("ransac", 2), ("sc2", 0)]
    assert not any(a.ok for a in result.attempts[:3])
    assert result.ok and result.estimator == "sc2" and result.hypothesis == 0
    assert result.confidence == result.attempts[3].confidence
    truth = sample_pair().transform
    np.testing.assert_allclose(result.transform[:3, 3], truth[:3, 3], atol=0.5)
    body = result.to_dict()
    assert body["estimator"] == "sc2"
    assert [a["estimator"] for a in body["attempts"]] == ["ransac", "ransac", "ransac", "sc2"]
    assert set(body["attempts"][0]) == {"estimator", "hypothesis", "confidence", "ok", "time_ms"}


def test_alternatives_look_beyond_the_earlier_answers_inliers(registrar, encodings, monkeypatch):
    """Each alternative is estimated on exactly the correspondences outside the inlier sets of
    every earlier candidate, and reports its inliers among all of them."""
    import ugp_core.pipeline.registrar as registrar_module

    seen: list[int] = []
    estimate = registrar_module.estimate_transform

    def recording(correspondences, estimator, matching):
        seen.append(len(correspondences))
        return estimate(correspondences, estimator, matching)

    monkeypatch.setattr(registrar_module, "estimate_transform", recording)
    candidates = registrar.match_with_features(*encodings, "ransac", alternatives=2)
    first, second, third = (registration for registration, _ in candidates)
    total = first.num_correspondences
    assert seen[0] == total and first.inliers > 0
    assert seen[1] == total - first.inliers  # the first answer's inliers left out
    assert seen[2] <= seen[1] - (second.inliers > 0)  # and the second's too
    assert [r.hypothesis for r in (first, second, third)] == [0, 1, 2]


def test_an_explicit_estimator_is_tried_first(registrar, encodings, ransac_never_ok):
    result = registrar.match(*encodings, estimator="lgr")
    assert result.attempts[0].estimator == "lgr"
    assert result.estimator == "lgr" and len(result.attempts) == 1  # lgr's answer is ok


def test_fallback_off_answers_with_the_requested_estimator_alone(
    registrar, encodings, ransac_never_ok, monkeypatch
):
    result = registrar.match(*encodings, fallback=False)
    assert result.estimator == "ransac" and not result.ok and len(result.attempts) == 1
    ((calibration, features),) = registrar.match_with_features(*encodings, "ransac")  # no chain
    assert calibration.estimator == "ransac" and not calibration.ok and features.shape == (6,)
    alternatives = registrar.match_with_features(*encodings, "ransac", alternatives=2)
    assert [r.hypothesis for r, _ in alternatives] == [0, 1, 2]
    assert all(r.estimator == "ransac" for r, _ in alternatives)
    monkeypatch.setattr(registrar, "fallback", None)  # a registrar built without a chain
    assert [a.estimator for a in registrar.match(*encodings).attempts] == ["ransac"]


# The service: the chain's fields in the JSON answer, its settings.


class ChainedFakeRegistrar(FakeRegistrar):
    """The fake Kabsch registrar behind the real run_chain: RANSAC's answer is scripted not ok."""

    def match(
        self,
        source: FakeEncoding,
        target: FakeEncoding,
        estimator: str = "ransac",
        return_correspondences: bool = False,
        refine: bool = True,
        fallback: bool = True,
    ) -> Registration:
        def attempt(step: ChainStep) -> Registration:
            result = super(ChainedFakeRegistrar, self).match(
                source, target, step.estimator, return_correspondences
            )
            return dataclasses.replace(
                result, ok=step.estimator != "ransac", hypothesis=step.hypothesis
            )

        steps = FallbackConfig().order(estimator) if fallback else (ChainStep(estimator),)
        return run_chain(steps, attempt, budget_ms=10_000.0)


def test_service_json_says_which_estimator_answered_and_what_was_tried():
    pair = make_pair(seed=4)
    with TestClient(create_app(Settings(), ChainedFakeRegistrar())) as client:
        wait_ready(client.get)
        response = client.post("/register", json=json_body(pair.source, pair.target))
    assert response.status_code == 200
    body = response.json()
    assert body["estimator"] == "sc2" and body["ok"] is True
    assert [(a["estimator"], a["hypothesis"], a["ok"]) for a in body["attempts"]] == [
        ("ransac", 0, False),
        ("ransac", 1, False),
        ("ransac", 2, False),
        ("sc2", 0, True),
    ]
    assert all(a["time_ms"] >= 0.0 and 0.0 <= a["confidence"] <= 1.0 for a in body["attempts"])


def test_service_settings_configure_the_registrars_chain(monkeypatch):
    import ugp_core.pipeline

    built: list[dict] = []
    monkeypatch.setattr(ugp_core.pipeline, "Registrar", lambda **kwargs: built.append(kwargs))
    monkeypatch.setenv("UGP_FALLBACK_BUDGET_MS", "250")
    load_registrar(Settings())
    assert built[-1]["fallback"] == FallbackConfig(budget_ms=250.0)
    monkeypatch.setenv("UGP_FALLBACK_ALTERNATIVES", "0")
    load_registrar(Settings())
    assert built[-1]["fallback"] == FallbackConfig(budget_ms=250.0, alternatives=0)
    monkeypatch.setenv("UGP_FALLBACK_ALTERNATIVES", "9")
    with pytest.raises(ValueError, match="fallback_alternatives"):
        Settings()
    monkeypatch.delenv("UGP_FALLBACK_ALTERNATIVES")
    monkeypatch.setenv("UGP_FALLBACK", "false")
    load_registrar(Settings())
    assert built[-1]["fallback"] is None
