"""The HTTP layer in-process (TestClient) with the fake Kabsch registrar: answers, cache, metrics,
auth, readiness."""

from __future__ import annotations

import threading
from collections.abc import Iterator

import numpy as np
import pytest
from fastapi.testclient import TestClient
from pydantic import SecretStr

from helpers.fake_registrar import FakeRegistrar
from helpers.live_service import (
    bin_files,
    json_body,
    make_pair,
    metric,
    metric_values,
    npy_bytes,
    wait_ready,
)
from service.app import create_app
from service.settings import Settings
from ugp_core.config import DEFAULT_ESTIMATOR
from ugp_core.pipeline.errors import InvalidPointCloud


@pytest.fixture
def registrar() -> FakeRegistrar:
    return FakeRegistrar()


@pytest.fixture
def client(registrar: FakeRegistrar) -> Iterator[TestClient]:
    with TestClient(create_app(Settings(), registrar)) as test_client:
        wait_ready(test_client.get)
        yield test_client


def assert_correct(body: dict, transform: np.ndarray) -> None:
    estimate = np.asarray(body["transform"])
    assert estimate.shape == (4, 4)
    np.testing.assert_allclose(estimate, transform, atol=1e-4)
    np.testing.assert_array_equal(np.asarray(body["rotation"]), estimate[:3, :3])
    np.testing.assert_array_equal(np.asarray(body["translation"]), estimate[:3, 3])


def test_json_registration_returns_the_true_transform(client):
    pair = make_pair(seed=1)
    response = client.post("/register", json=json_body(pair.source, pair.target))
    assert response.status_code == 200
    body = response.json()
    assert_correct(body, pair.transform)
    assert body["ok"] is True and body["confidence"] == 1.0
    assert body["inliers"] == body["num_correspondences"] == len(pair.source)
    assert body["model"] == {"name": "fake-kabsch", "version": "test"}
    assert body["estimator"] == DEFAULT_ESTIMATOR and body["correspondences"] is None
    assert {
        "parse",
        "queue_wait",
        "encode_source",
        "encode_target",
        "match",
        "match.estimate",
        "total",
    } <= set(body["timings_ms"])


@pytest.mark.parametrize(
    "files, data",
    [
        pytest.param(None, {}, id="bin-by-extension"),
        pytest.param("npy", {}, id="npy-by-extension"),
        pytest.param("noext", {"format": "NPY"}, id="format-field"),
    ],
)
def test_multipart_and_json_give_the_same_answer(client, files, data):
    pair = make_pair(seed=2)
    json_answer = client.post("/register", json=json_body(pair.source, pair.target)).json()
    if files is None:
        parts = bin_files(pair.source, pair.target)
    else:
        suffix = ".npy" if files == "npy" else ""
        parts = {
            "source": (f"a{suffix}", npy_bytes(pair.source), "application/octet-stream"),
            "target": (f"b{suffix}", npy_bytes(pair.target), "application/octet-stream"),
        }
    response = client.post("/register", files=parts, data=data)
    assert response.status_code == 200, response.text
    file_answer = response.json()
    assert file_answer["transform"] == json_answer["transform"]
    for key in ("ok", "confidence", "inliers", "num_correspondences", "estimator"):
        assert file_answer[key] == json_answer[key]
    # The float32 points are identical either way, so both hit the same cache entries.
    assert file_answer["cache"] == {"source_hit": True, "target_hit": True}


def test_parameters_reach_the_registrar(client):
    pair = make_pair(seed=3, num_points=40)
    body = client.post(
        "/register",
        json=json_body(pair.source, pair.target, estimator="ransac", return_correspondences=True),
    ).json()
    assert body["estimator"] == "ransac"
    correspondences = np.asarray(body["correspondences"])
    assert correspondences.shape == (40, 6)
    np.testing.assert_array_equal(correspondences[:, :3], pair.source)
    form = client.post(
        "/register",
        files=bin_files(pair.source, pair.target),
        data={"estimator": "ransac", "return_correspondences": "true"},
    ).json()
    assert form["estimator"] == "ransac" and np.asarray(form["correspondences"]).shape == (40, 6)


def test_same_source_with_two_targets_encodes_the_source_once(client, registrar):
    first, second = make_pair(seed=4), make_pair(seed=5)
    a = client.post("/register", json=json_body(first.source, first.target)).json()
    b = client.post("/register", json=json_body(first.source, second.target)).json()
    assert a["cache"] == {"source_hit": False, "target_hit": False}
    assert b["cache"] == {"source_hit": True, "target_hit": False}
    assert registrar.encode_calls - 2 == 3  # minus the warm-up pair
    values = metric_values(client.get("/metrics").text)
    assert metric(values, "ugp_encoding_cache_hits_total") == 1
    assert metric(values, "ugp_encoding_cache_misses_total") == 3
    assert metric(values, "ugp_stage_duration_seconds_count", stage="encode") == 3


def test_the_two_scans_of_a_request_encode_side_by_side():
    registrar = FakeRegistrar(encode_delay_s=0.3)
    with TestClient(create_app(Settings(cache_memory_mb=0), registrar)) as client:
        wait_ready(client.get)
        pair = make_pair(seed=6)
        registrar.most_encodes_running = 0  # forget the warm-up
        response = client.post("/register", json=json_body(pair.source, pair.target))
        assert response.status_code == 200
        assert registrar.most_encodes_running == 2


class FarSourceRefused(FakeRegistrar):
    """Refuses (as the real encoder refuses unusable clouds) any cloud beyond 1 km in x."""

    def _encode(self, points: np.ndarray):
        encoding = super()._encode(points)
        if points[:, 0].min() > 1000.0:
            raise InvalidPointCloud.build("points", "beyond 1 km", "a local frame")
        return encoding


class BuggyEncoder(FakeRegistrar):
    """An internal bug that happens to raise ValueError (as numpy does for many mistakes); after
    the start-up self-check, which must pass for the service to become ready."""

    def _encode(self, points: np.ndarray):
        if self.encode_calls > 2:
            raise ValueError("operands could not be broadcast together")
        return super()._encode(points)


def test_an_internal_value_error_is_a_logged_500_not_the_clients_422():
    with TestClient(
        create_app(Settings(cache_memory_mb=0), BuggyEncoder()), raise_server_exceptions=False
    ) as client:
        wait_ready(client.get)
        pair = make_pair(seed=8)
        response = client.post("/register", json=json_body(pair.source, pair.target))
        assert response.status_code == 500
        assert response.json()["error"]["field"] == "service"
        assert metric(metric_values(client.get("/metrics").text), "ugp_unhandled_errors_total") == 1


def test_a_bad_source_is_answered_only_after_its_target_encode_ends():
    registrar = FarSourceRefused(encode_delay_s=0.3)
    with TestClient(create_app(Settings(cache_memory_mb=0), registrar)) as client:
        wait_ready(client.get)
        pair = make_pair(seed=7)
        calls_before = registrar.encode_calls
        response = client.post(
            "/register", json=json_body(pair.source + np.float32(5000.0), pair.target)
        )
        assert response.status_code == 422
        assert response.json()["error"]["field"] == "source.points"
        assert registrar.encode_calls - calls_before == 2  # the target's encode had started
        assert registrar.encodes_running == 0  # and had ended before the answer (slot bound holds)


def test_metrics_count_requests_by_route_and_status_and_time_stages(client):
    pair = make_pair(seed=6)
    for _ in range(2):
        client.post("/register", json=json_body(pair.source, pair.target))
    client.post("/register", json={"source": {"points": []}})
    client.get("/no-such-route")
    text = client.get("/metrics").text
    values = metric_values(text)
    assert (
        metric(values, "ugp_http_requests_total", route="/register", method="POST", status="200")
        == 2
    )
    assert (
        metric(values, "ugp_http_requests_total", route="/register", method="POST", status="422")
        == 1
    )
    assert (
        metric(values, "ugp_http_requests_total", route="unmatched", method="GET", status="404")
        == 1
    )
    assert metric(values, "ugp_http_request_duration_seconds_count", route="/register") == 3
    for stage in ("parse", "queue_wait", "match", "match.estimate"):
        assert metric(values, "ugp_stage_duration_seconds_count", stage=stage) == 2
    # The scrape itself is in flight while the gauge is read.
    assert metric(values, "ugp_http_requests_in_flight") == 1
    assert metric(values, "ugp_inferences_running") == 0
    assert metric(values, "ugp_unhandled_errors_total") == 0
    assert metric(values, "ugp_encoding_cache_entries") == 2


def test_model_route_serves_json_safe_metadata(client):
    body = client.get("/v1/model").json()
    assert (
        body["name"] == "fake-kabsch" and body["min_points"] == 16 and body["max_points"] == 500_000
    )
    assert body["metadata"]["limits"] == [0, 1, 2]
    assert body["metadata"]["voxel_size"] == pytest.approx(0.3)


def test_api_key_guards_every_route_but_the_health_checks():
    settings = Settings(api_key=SecretStr("s3cret"))
    pair = make_pair(seed=7)
    with TestClient(create_app(settings, FakeRegistrar())) as guarded:
        wait_ready(guarded.get)
        assert guarded.get("/healthz").status_code == 200
        for method, path in (("post", "/register"), ("get", "/v1/model"), ("get", "/metrics")):
            for headers, problem in (
                ({}, "missing API key"),
                ({"X-API-Key": "guess"}, "wrong API key"),
            ):
                response = getattr(guarded, method)(path, headers=headers)
                assert response.status_code == 401, path
                assert response.json()["error"]["field"] == "X-API-Key"
                assert response.json()["error"]["problem"] == problem
                assert response.headers["WWW-Authenticate"] == "ApiKey"
        good = {"X-API-Key": "s3cret"}
        assert (
            guarded.post(
                "/register", json=json_body(pair.source, pair.target), headers=good
            ).status_code
            == 200
        )
        assert guarded.get("/v1/model", headers=good).status_code == 200
        assert guarded.get("/metrics", headers=good).status_code == 200


def test_not_ready_until_the_warm_up_finishes():
    release = threading.Event()
    registrar = FakeRegistrar(release=release)
    pair = make_pair(seed=8)
    with TestClient(create_app(Settings(), registrar)) as test_client:
        assert test_client.get("/healthz").json() == {"status": "ok"}
        waiting = test_client.get("/readyz")
        assert waiting.status_code == 503 and waiting.json() == {
            "ready": False,
            "detail": "warming up",
        }
        refused = test_client.post("/register", json=json_body(pair.source, pair.target))
        assert refused.status_code == 503 and refused.headers["Retry-After"].isdigit()
        assert refused.json()["error"]["field"] == "service"
        release.set()
        wait_ready(test_client.get)
        assert test_client.get("/readyz").json() == {"ready": True, "detail": "ready"}
        assert (
            test_client.post("/register", json=json_body(pair.source, pair.target)).status_code
            == 200
        )


def test_a_model_that_fails_to_load_makes_health_fail(tmp_path):
    settings = Settings(model_path=tmp_path / "missing.onnx")
    with TestClient(create_app(settings)) as test_client:
        for _ in range(500):
            if test_client.get("/healthz").status_code == 503:
                break
            threading.Event().wait(0.01)
        health = test_client.get("/healthz")
        assert health.status_code == 503 and health.json()["error"]["field"] == "service"
        ready = test_client.get("/readyz")
        assert ready.status_code == 503 and ready.json()["ready"] is False
        assert ready.json()["detail"].startswith("model load or warm-up failed")


def test_openapi_documents_every_field_with_an_example(client):
    schema = client.get("/openapi.json").json()
    components = schema["components"]["schemas"]
    documented = [
        "RegisterJSONRequest",
        "RegisterMultipartRequest",
        "PointCloudIn",
        "RegisterResponse",
        "ModelInfo",
        "CacheInfo",
        "ErrorDetail",
        "ErrorResponse",
        "HealthResponse",
        "ReadyResponse",
        "ModelResponse",
    ]
    for name in documented:
        for field_name, field_schema in components[name]["properties"].items():
            assert field_schema.get("examples"), f"{name}.{field_name} has no example"
    body = schema["paths"]["/register"]["post"]["requestBody"]["content"]
    assert set(body) == {"application/json", "multipart/form-data"}
