"""A real uvicorn on 127.0.0.1 (fake registrar): answers over HTTP, and overload behaviour."""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import numpy as np

from helpers.fake_registrar import FakeRegistrar
from helpers.live_service import (
    bin_files,
    json_body,
    live_server,
    make_pair,
    metric,
    metric_values,
)
from service.settings import Settings

SLOW_ENCODE_S = 1.0
QUEUE_WAIT_S = 0.2


def test_multipart_and_json_agree_over_http_and_are_correct():
    pair = make_pair(seed=21, num_points=500)
    with live_server() as server:
        as_json = server.client.post("/register", json=json_body(pair.source, pair.target))
        as_files = server.client.post("/register", files=bin_files(pair.source, pair.target))
        assert as_json.status_code == as_files.status_code == 200
        assert as_json.json()["transform"] == as_files.json()["transform"]
        np.testing.assert_allclose(
            np.asarray(as_json.json()["transform"]), pair.transform, atol=1e-4
        )


def wait_until_running(client: httpx.Client, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if metric(metric_values(client.get("/metrics").text), "ugp_inferences_running") == 1:
            return
        time.sleep(0.005)
    raise AssertionError("the first request never started running")


def test_overload_answers_503_with_retry_after_quickly_and_recovers():
    settings = Settings(
        max_concurrent_inferences=1, max_queued_requests=1, queue_wait_limit_s=QUEUE_WAIT_S
    )
    pairs = [make_pair(seed=30 + i) for i in range(5)]
    with live_server(settings, FakeRegistrar(encode_delay_s=SLOW_ENCODE_S)) as server:

        def post(pair):
            start = time.perf_counter()
            response = server.client.post("/register", json=json_body(pair.source, pair.target))
            return response, time.perf_counter() - start

        with ThreadPoolExecutor(max_workers=4) as pool:
            running = pool.submit(post, pairs[0])
            wait_until_running(server.client)
            refused = [
                future.result() for future in [pool.submit(post, pair) for pair in pairs[1:4]]
            ]
            first, first_s = running.result()

        assert first.status_code == 200
        np.testing.assert_allclose(
            np.asarray(first.json()["transform"]), pairs[0].transform, atol=1e-4
        )
        assert first_s >= SLOW_ENCODE_S  # its two scans encode side by side
        for response, seconds in refused:
            assert response.status_code == 503
            assert int(response.headers["Retry-After"]) >= 1
            assert response.json()["error"]["field"] == "service"
            # Refused without waiting for the running job (two slow encodes): at most the queue wait
            # plus overhead, which on this shared 2-core box is measured against the job itself.
            assert seconds < first_s - QUEUE_WAIT_S, ([s for _, s in refused], first_s)
        # The slot was freed: the next request runs normally.
        after = server.client.post("/register", json=json_body(pairs[4].source, pairs[4].target))
        assert after.status_code == 200
        values = metric_values(server.client.get("/metrics").text)
        refusals = sum(
            metric(values, "ugp_overload_refusals_total", reason=r)
            for r in ("queue_full", "queue_wait")
        )
        assert refusals == 3
        assert (
            metric(
                values, "ugp_http_requests_total", route="/register", method="POST", status="503"
            )
            == 3
        )
        assert metric(values, "ugp_inference_requests_admitted") == 0
