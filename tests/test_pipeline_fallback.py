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
from ugp_core.pipeline.fallback import FallbackConfig, run_chain
from ugp_core.pipeline.registration import Registration

ALL_ESTIMATORS = ("ransac", "sc2", "lgr")


def answer(estimator: str, confidence: float, ok: bool) -> Registration:
    return Registration(
        transform=np.eye(4),
        ok=ok,
        confidence=confidence,
        inliers=0,
        num_correspondences=0,
        timings_ms={},
        estimator=estimator,
    )


class Script:
    """attempt(estimator) -> the scripted answer of that estimator; records the calls."""

    def __init__(self, answers: dict[str, tuple[float, bool]], delay_s: float = 0.0) -> None:
        self.answers = answers
        self.delay_s = delay_s
        self.calls: list[str] = []

    def __call__(self, estimator: str) -> Registration:
        self.calls.append(estimator)
        time.sleep(self.delay_s)
        return answer(estimator, *self.answers[estimator])


def test_an_ok_first_answer_ends_the_chain_with_one_attempt():
    script = Script({"ransac": (0.9, True), "sc2": (0.99, True), "lgr": (0.99, True)})
    result = run_chain(ALL_ESTIMATORS, script, budget_ms=10_000.0)
    assert script.calls == ["ransac"]
    assert result.estimator == "ransac" and result.ok
    assert [(a.estimator, a.confidence, a.ok) for a in result.attempts] == [("ransac", 0.9, True)]


def test_a_not_ok_first_answer_tries_on_until_one_is_ok():
    script = Script({"ransac": (0.3, False), "sc2": (0.8, True), "lgr": (0.99, True)})
    result = run_chain(ALL_ESTIMATORS, script, budget_ms=10_000.0)
    assert script.calls == ["ransac", "sc2"]
    assert result.estimator == "sc2" and result.ok and result.confidence == 0.8
    assert [(a.estimator, a.ok) for a in result.attempts] == [("ransac", False), ("sc2", True)]
    assert all(a.time_ms >= 0.0 for a in result.attempts)


def test_without_an_ok_answer_the_most_confident_one_is_returned():
    script = Script({"ransac": (0.3, False), "sc2": (0.45, False), "lgr": (0.2, False)})
    result = run_chain(ALL_ESTIMATORS, script, budget_ms=10_000.0)
    assert script.calls == list(ALL_ESTIMATORS)
    assert result.estimator == "sc2" and not result.ok and result.confidence == 0.45
    assert [a.estimator for a in result.attempts] == list(ALL_ESTIMATORS)


def test_an_ok_answer_wins_over_a_more_confident_one_that_is_not():
    # Each estimator has its own calibrated threshold, so ok does not follow confidence alone.
    script = Script({"ransac": (0.6, False), "sc2": (0.55, True), "lgr": (0.99, True)})
    result = run_chain(ALL_ESTIMATORS, script, budget_ms=10_000.0)
    assert result.estimator == "sc2" and result.ok


def test_the_budget_stops_the_chain_before_an_attempt_that_would_not_fit():
    slow = Script({e: (0.1, False) for e in ALL_ESTIMATORS}, delay_s=0.06)
    result = run_chain(ALL_ESTIMATORS, slow, budget_ms=100.0)  # 60 ms used + 60 ms > 100 ms
    assert slow.calls == ["ransac"] and len(result.attempts) == 1
    roomy = Script({e: (0.1, False) for e in ALL_ESTIMATORS}, delay_s=0.06)
    assert len(run_chain(ALL_ESTIMATORS, roomy, budget_ms=10_000.0).attempts) == 3


def test_the_budget_counts_a_slower_estimator_at_its_relative_cost():
    # RANSAC's 30 ms predict SC2 at ATTEMPT_COST["sc2"] x 30 = 75 ms: 30 + 75 > 80 ms, so SC2 is
    # not started (the longest attempt alone, 30 ms, would have predicted 60 ms and started it).
    script = Script({e: (0.1, False) for e in ALL_ESTIMATORS}, delay_s=0.03)
    result = run_chain(ALL_ESTIMATORS, script, budget_ms=80.0)
    assert script.calls == ["ransac"] and len(result.attempts) == 1


def test_the_requested_estimator_comes_first_and_config_is_checked():
    config = FallbackConfig()
    assert config.order("lgr") == ("lgr", "ransac", "sc2")
    assert config.order("ransac") == ("ransac", "sc2", "lgr")
    assert FallbackConfig(estimators=("sc2",)).order("lgr") == ("lgr", "sc2")
    with pytest.raises(ValueError, match="unknown fallback estimators"):
        FallbackConfig(estimators=("icp",))
    with pytest.raises(ValueError, match="budget_ms"):
        FallbackConfig(budget_ms=0.0)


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
    assert [a.estimator for a in result.attempts][:2] == ["ransac", "sc2"]
    assert not result.attempts[0].ok
    assert result.ok and result.estimator == "sc2"
    assert result.confidence == result.attempts[1].confidence
    truth = sample_pair().transform
    np.testing.assert_allclose(result.transform[:3, 3], truth[:3, 3], atol=0.5)
    body = result.to_dict()
    assert body["estimator"] == "sc2"
    assert [a["estimator"] for a in body["attempts"]] == ["ransac", "sc2"]
    assert set(body["attempts"][0]) == {"estimator", "confidence", "ok", "time_ms"}


def test_an_explicit_estimator_is_tried_first(registrar, encodings, ransac_never_ok):
    result = registrar.match(*encodings, estimator="lgr")
    assert result.attempts[0].estimator == "lgr"
    assert result.estimator == "lgr" and len(result.attempts) == 1  # lgr's answer is ok


def test_fallback_off_answers_with_the_requested_estimator_alone(
    registrar, encodings, ransac_never_ok, monkeypatch
):
    result = registrar.match(*encodings, fallback=False)
    assert result.estimator == "ransac" and not result.ok and len(result.attempts) == 1
    calibration, _ = registrar.match_with_features(*encodings, "ransac")  # never chains
    assert calibration.estimator == "ransac" and not calibration.ok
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
        def attempt(name: str) -> Registration:
            result = super(ChainedFakeRegistrar, self).match(
                source, target, name, return_correspondences
            )
            return dataclasses.replace(result, ok=name != "ransac")

        order = FallbackConfig().order(estimator) if fallback else (estimator,)
        return run_chain(order, attempt, budget_ms=10_000.0)


def test_service_json_says_which_estimator_answered_and_what_was_tried():
    pair = make_pair(seed=4)
    with TestClient(create_app(Settings(), ChainedFakeRegistrar())) as client:
        wait_ready(client.get)
        response = client.post("/register", json=json_body(pair.source, pair.target))
    assert response.status_code == 200
    body = response.json()
    assert body["estimator"] == "sc2" and body["ok"] is True
    assert [(a["estimator"], a["ok"]) for a in body["attempts"]] == [
        ("ransac", False),
        ("sc2", True),
    ]
    assert all(a["time_ms"] >= 0.0 and 0.0 <= a["confidence"] <= 1.0 for a in body["attempts"])


def test_service_settings_configure_the_registrars_chain(monkeypatch):
    import ugp_core.pipeline

    built: list[dict] = []
    monkeypatch.setattr(ugp_core.pipeline, "Registrar", lambda **kwargs: built.append(kwargs))
    monkeypatch.setenv("UGP_FALLBACK_BUDGET_MS", "250")
    load_registrar(Settings())
    assert built[-1]["fallback"] == FallbackConfig(budget_ms=250.0)
    monkeypatch.setenv("UGP_FALLBACK", "false")
    load_registrar(Settings())
    assert built[-1]["fallback"] is None
