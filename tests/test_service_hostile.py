"""Hostile requests over real HTTP: each answers a precise 4xx fast, with bounded memory.

Each test reproduces one case of the adversarial review (issue 15): header-declared bombs,
a JSON body of millions of rows, stalled uploads beside a legitimate client, invented HTTP
methods, a client leaving mid-body, and lattices forming thousands of superpoints. The time
bounds are generous (CI runs on 2 shared cores); the memory bounds are what matter.
"""

from __future__ import annotations

import socket
import time

import numpy as np
import psutil
import pytest
from test_io_declared_sizes import HOSTILE

from helpers.live_service import json_body, live_server, make_pair, metric, metric_values
from service.settings import Settings
from ugp_core.io import encode_points
from ugp_core.pipeline import Registrar

MIB = 1024 * 1024
GENEROUS_S = 10.0


def _rss() -> int:
    return psutil.Process().memory_info().rss


def _raw_request(port: int, head: str, body: bytes = b"") -> socket.socket:
    sock = socket.create_connection(("127.0.0.1", port), timeout=30)
    sock.sendall(head.encode("latin-1") + b"\r\n\r\n" + body)
    return sock


def _status_of(sock: socket.socket) -> int:
    reply = sock.recv(4096)
    sock.close()
    return int(reply.split(b" ", 2)[1])


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_declared_size_bombs_answer_422_before_decoding(case):
    data, fmt = HOSTILE[case]
    with live_server() as server:
        before = _rss()
        start = time.perf_counter()
        answer = server.client.post(
            "/register",
            files={"source": (f"bomb.{fmt}", data), "target": (f"other.{fmt}", data)},
        )
        elapsed = time.perf_counter() - start
        grown = _rss() - before
    assert answer.status_code == 422, answer.text
    error = answer.json()["error"]
    assert error["field"] == "source" and "declares" in error["problem"]
    assert "UGP_MAX_POINTS" in error["allowed"] or "UGP_MAX_DECODED_MB" in error["allowed"]
    assert elapsed < GENEROUS_S and grown < 100 * MIB, (elapsed, grown)


def test_json_with_millions_of_rows_is_refused_before_decoding():
    body = b'{"source": {"points": [' + b"[0,0,0]," * 8_000_000 + b'[0,0,0]]}, "target": 1}'
    assert len(body) > 60 * MIB
    with live_server() as server:
        before = _rss()
        start = time.perf_counter()
        answer = server.client.post(
            "/register", content=body, headers={"content-type": "application/json"}
        )
        elapsed = time.perf_counter() - start
        grown = _rss() - before
    assert answer.status_code == 422, answer.text
    assert "too many points" in answer.json()["error"]["problem"]
    assert "UGP_MAX_POINTS" in answer.json()["error"]["allowed"]
    # The body itself is 64 MB (held by the client and once by the server), nothing more.
    assert elapsed < GENEROUS_S and grown < 300 * MIB, (elapsed, grown)


def test_stalled_uploads_do_not_lock_out_a_legitimate_client():
    settings = Settings(body_read_timeout_s=3.0, max_queued_requests=4)
    pair = make_pair(seed=3, num_points=300)
    with live_server(settings) as server:
        port = int(server.url.rsplit(":", 1)[1])
        stalled = [
            _raw_request(
                port,
                "POST /register HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                "Content-Length: 100000",
                b"{",
            )
            for _ in range(5)
        ]
        time.sleep(0.3)
        start = time.perf_counter()
        answer = server.client.post("/register", json=json_body(pair.source, pair.target))
        served_s = time.perf_counter() - start
        statuses = [_status_of(sock) for sock in stalled]
    assert answer.status_code == 200, answer.text
    assert served_s < 2.0, served_s  # well before the stalled bodies time out
    assert statuses == [408] * 5


def test_invented_methods_do_not_mint_metric_series():
    with live_server() as server:
        port = int(server.url.rsplit(":", 1)[1])
        baseline = len(server.client.get("/metrics").text)
        for index in range(60):
            method = f"X{index:02d}" + "M" * 200
            _status_of(_raw_request(port, f"{method} /register HTTP/1.1\r\nHost: x"))
        text = server.client.get("/metrics").text
    assert "MMMMMMMM" not in text
    assert 'method="other"' in text
    assert len(text) < baseline + 4096


def test_client_leaving_mid_body_is_not_a_server_error():
    with live_server() as server:
        port = int(server.url.rsplit(":", 1)[1])
        sock = _raw_request(
            port,
            "POST /register HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            "Content-Length: 100000",
            b'{"source": ',
        )
        time.sleep(0.2)
        sock.close()
        time.sleep(0.5)
        values = metric_values(server.client.get("/metrics").text)
    assert metric(values, "ugp_unhandled_errors_total") == 0
    assert (
        metric(values, "ugp_http_requests_total", route="/register", method="POST", status="500")
        == 0
    )


def _lattice_json(side: int) -> dict:
    grid = np.stack(np.meshgrid(*[np.arange(side) * 5.0] * 3, indexing="ij"), -1).reshape(-1, 3)
    return json_body(grid, grid + np.float64(0.5))


@pytest.mark.parametrize("side", [12, 15])
def test_superpoint_lattices_answer_422_with_bounded_memory(side):
    with live_server(Settings(num_threads=1), registrar=Registrar(num_threads=1)) as server:
        before = _rss()
        start = time.perf_counter()
        answer = server.client.post("/register", json=_lattice_json(side))
        elapsed = time.perf_counter() - start
        grown = _rss() - before
    assert answer.status_code == 422, answer.text
    error = answer.json()["error"]
    assert f"{side**3} superpoints" in error["problem"], error
    assert elapsed < GENEROUS_S and grown < 100 * MIB, (elapsed, grown)


def test_bodies_in_flight_are_bounded_in_bytes():
    settings = Settings(max_body_bytes_in_flight=256 * 1024)
    pair = make_pair(seed=4, num_points=4000)  # about 0.3 MB as JSON
    small = make_pair(seed=5, num_points=300)
    with live_server(settings) as server:
        refused = server.client.post("/register", json=json_body(pair.source, pair.target))
        served = server.client.post("/register", json=json_body(small.source, small.target))
        values = metric_values(server.client.get("/metrics").text)
    assert refused.status_code == 503 and "Retry-After" in refused.headers
    assert "body bytes" in refused.json()["error"]["problem"]
    assert metric(values, "ugp_overload_refusals_total", reason="body_bytes") == 1
    # The refused body's bytes were given back: the next request fits.
    assert served.status_code == 200, served.text


def _truncated_las() -> bytes:
    data = encode_points(make_pair(seed=6, num_points=50).source, "las")
    return data[: len(data) - 25 * 20]  # half of the 50 20-byte records


_PLY_NEGATIVE_LIST = (
    b"ply\nformat ascii 1.0\nelement vertex 2\nproperty list uchar int extra\n"
    b"property float x\nproperty float y\nproperty float z\nend_header\n0 1 2 3\n-1 7 1 2 3\n"
)


@pytest.mark.parametrize(
    ("name", "data", "problem"),
    [
        ("half.las", _truncated_las(), "truncated file: LAS file"),
        ("minus.ply", _PLY_NEGATIVE_LIST, "the length -1"),
    ],
)
def test_malformed_files_answer_422_naming_the_problem(name, data, problem):
    with live_server() as server:
        answer = server.client.post(
            "/register", files={"source": (name, data), "target": (name, data + b"\n")}
        )
    assert answer.status_code == 422, answer.text
    error = answer.json()["error"]
    assert error["field"] == "source" and problem in error["problem"], error
