"""The bad-input matrix: every malformed request gets the documented 4xx naming the field; no 5xx.

Each case runs in-process (TestClient) and against a real uvicorn on 127.0.0.1, where the body
limit meets a real streamed upload. After the matrix, the catch-all 500 handler must not have
been reached.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from helpers.fake_registrar import FAKE_MIN_POINTS, FakeRegistrar
from helpers.live_service import (
    kitti_bin,
    live_server,
    make_pair,
    metric,
    metric_values,
    npy_bytes,
    wait_ready,
)
from service.app import create_app
from service.settings import Settings

MAX_POINTS = 300
MAX_REQUEST_BYTES = 256 * 1024

PAIR = make_pair(seed=11, num_points=100)
SRC = PAIR.source.tolist()
TGT = PAIR.target.tolist()
JSON_HEADERS = {"content-type": "application/json"}


def cloud(points: Any) -> dict[str, Any]:
    return {"points": points}


def replace_row(points: list, row: int, value: Any) -> list:
    return points[:row] + [value] + points[row + 1 :]


def text_json(text: str) -> dict[str, Any]:
    """A raw JSON text (for literals json.dumps would not write, like NaN)."""
    return {"content": text.encode(), "headers": JSON_HEADERS}


def files(
    source: tuple | None = ("s.bin", kitti_bin(PAIR.source)),
    target: tuple | None = ("t.bin", kitti_bin(PAIR.target)),
):
    parts = {}
    for name, part in (("source", source), ("target", target)):
        if part is not None:
            parts[name] = (part[0], part[1], "application/octet-stream")
    return parts


def chunks(total_bytes: int, chunk_bytes: int = 16 * 1024) -> Iterator[bytes]:
    """A body without Content-Length (chunked transfer): only counting can catch its size."""
    sent = 0
    while sent < total_bytes:
        yield b" " * chunk_bytes
        sent += chunk_bytes


FEW = SRC[: FAKE_MIN_POINTS - 1]
MANY = (np.random.default_rng(0).uniform(-10, 10, size=(MAX_POINTS + 1, 3))).tolist()
SAME_POINT = [[1.0, 2.0, 3.0]] * (FAKE_MIN_POINTS + 4)

# (id, request keyword arguments, status, field)
CASES: list[tuple[str, dict[str, Any], int, str]] = [
    ("malformed-json", text_json('{"source": {"points": [[1, 2, 3]'), 400, "body"),
    ("empty-json-body", {"content": b"", "headers": JSON_HEADERS}, 400, "body"),
    ("json-not-an-object", {"json": [1, 2, 3]}, 422, "body"),
    ("missing-target", {"json": {"source": cloud(SRC)}}, 422, "target"),
    (
        "points-not-a-list",
        {"json": {"source": cloud("many"), "target": cloud(TGT)}},
        422,
        "source.points",
    ),
    (
        "point-with-2-coordinates",
        {"json": {"source": cloud(replace_row(SRC, 5, [1.0, 2.0])), "target": cloud(TGT)}},
        422,
        "source.points.5.2",
    ),
    (
        "point-with-4-coordinates",
        {"json": {"source": cloud(SRC), "target": cloud(replace_row(TGT, 7, [1, 2, 3, 4]))}},
        422,
        "target.points.7",
    ),
    (
        "string-coordinate",
        {"json": {"source": cloud(replace_row(SRC, 0, [1, "x", 3])), "target": cloud(TGT)}},
        422,
        "source.points.0.1",
    ),
    (
        "nan",
        text_json('{"source": {"points": [[NaN, 0, 0]]}, "target": {"points": [[1, 2, 3]]}}'),
        422,
        "source.points.0.0",
    ),
    (
        "infinity",
        text_json('{"source": {"points": [[1, 2, 3]]}, "target": {"points": [[1, -Infinity, 3]]}}'),
        422,
        "target.points.0.1",
    ),
    (
        "beyond-float32",
        text_json('{"source": {"points": [[1e39, 0, 0]]}, "target": {"points": [[1, 2, 3]]}}'),
        422,
        "source.points.0.0",
    ),
    (
        "beyond-local-frame",
        {"json": {"source": cloud(replace_row(SRC, 3, [4.5e6, 0.0, 0.0])), "target": cloud(TGT)}},
        422,
        "source.points.3.0",
    ),
    ("empty-cloud", {"json": {"source": cloud([]), "target": cloud(TGT)}}, 422, "source.points"),
    (
        "too-few-points",
        {"json": {"source": cloud(SRC), "target": cloud(FEW)}},
        422,
        "target.points",
    ),
    (
        "too-many-points",
        {"json": {"source": cloud(MANY), "target": cloud(TGT)}},
        422,
        "source.points",
    ),
    (
        "identical-clouds",
        {"json": {"source": cloud(SRC), "target": cloud(SRC)}},
        422,
        "target.points",
    ),
    (
        "degenerate-cloud",
        {"json": {"source": cloud(SAME_POINT), "target": cloud(TGT)}},
        422,
        "source.points",
    ),
    (
        "bad-estimator",
        {"json": {"source": cloud(SRC), "target": cloud(TGT), "estimator": "icp"}},
        422,
        "estimator",
    ),
    (
        "bad-flag",
        {"json": {"source": cloud(SRC), "target": cloud(TGT), "return_correspondences": "maybe"}},
        422,
        "return_correspondences",
    ),
    (
        "unknown-field",
        {"json": {"source": cloud(SRC), "target": cloud(TGT), "voxel": 0.1}},
        422,
        "voxel",
    ),
    (
        "oversized-declared",
        {"content": b" " * (MAX_REQUEST_BYTES + 1), "headers": JSON_HEADERS},
        413,
        "body",
    ),
    (
        "oversized-streamed",
        {"content": lambda: chunks(4 * MAX_REQUEST_BYTES), "headers": JSON_HEADERS},
        413,
        "body",
    ),
    (
        "text-content-type",
        {"content": b"1 2 3", "headers": {"content-type": "text/plain"}},
        415,
        "Content-Type",
    ),
    ("no-content-type", {"content": b"1 2 3"}, 415, "Content-Type"),
    (
        "multipart-unknown-extension",
        {"files": files(source=("scan.xyz", b"1 2 3\n"))},
        422,
        "source",
    ),
    (
        "multipart-no-extension",
        {"files": files(target=("scan", kitti_bin(PAIR.target)))},
        422,
        "target",
    ),
    ("multipart-corrupt-bin", {"files": files(target=("t.bin", b"\x00" * 17))}, 422, "target"),
    (
        "multipart-corrupt-npy",
        {"files": files(source=("s.npy", b"\x93NUMPY garbage"))},
        422,
        "source",
    ),
    (
        "multipart-corrupt-pcd",
        {"files": files(source=("s.pcd", b"VERSION .7\nFIELDS x y\n"))},
        422,
        "source",
    ),
    ("multipart-empty-file", {"files": files(source=("s.bin", b""))}, 422, "source"),
    (
        "multipart-nan-in-file",
        {"files": files(source=("s.npy", npy_bytes(np.full((20, 3), np.nan))))},
        422,
        "source",
    ),
    (
        "multipart-too-few-points",
        {"files": files(source=("s.bin", kitti_bin(PAIR.source[:5])))},
        422,
        "source",
    ),
    (
        "multipart-too-many-points",
        {"files": files(target=("t.npy", npy_bytes(np.asarray(MANY))))},
        422,
        "target",
    ),
    (
        "multipart-identical",
        {"files": files(target=("t.bin", kitti_bin(PAIR.source)))},
        422,
        "target",
    ),
    ("multipart-bad-format-field", {"files": files(), "data": {"format": "xyz"}}, 422, "format"),
    ("multipart-wrong-format-field", {"files": files(), "data": {"format": "ply"}}, 422, "source"),
    ("multipart-missing-target", {"files": files(target=None)}, 422, "target"),
    (
        "multipart-source-as-text",
        {"files": files(source=None), "data": {"source": "1 2 3"}},
        422,
        "source",
    ),
    ("multipart-unknown-field", {"files": files(), "data": {"colour": "red"}}, 422, "colour"),
    ("multipart-bad-estimator", {"files": files(), "data": {"estimator": "icp"}}, 422, "estimator"),
    (
        "multipart-bad-flag",
        {"files": files(), "data": {"return_correspondences": "maybe"}},
        422,
        "return_correspondences",
    ),
    (
        "multipart-repeated-field",
        {"files": files(), "data": {"estimator": ["lgr", "ransac"]}},
        422,
        "estimator",
    ),
    (
        "multipart-no-boundary",
        {"content": b"--x\r\n", "headers": {"content-type": "multipart/form-data"}},
        400,
        "body",
    ),
    (
        "multipart-too-many-files",
        {
            "files": [
                ("source", ("a.bin", b"")),
                ("target", ("b.bin", b"")),
                ("extra", ("c.bin", b"")),
            ]
        },
        400,
        "body",
    ),
]


def app_settings() -> Settings:
    return Settings(max_points=MAX_POINTS, max_request_bytes=MAX_REQUEST_BYTES)


@pytest.fixture(scope="module", params=["in-process", "uvicorn"])
def client(request):
    if request.param == "in-process":
        with TestClient(create_app(app_settings(), FakeRegistrar())) as test_client:
            wait_ready(test_client.get)
            yield test_client
    else:
        with live_server(app_settings()) as server:
            yield server.client


@pytest.mark.parametrize(
    "kwargs, status, field", [case[1:] for case in CASES], ids=[case[0] for case in CASES]
)
def test_bad_input_gets_4xx_naming_the_field(client, kwargs, status, field):
    if callable(kwargs.get("content")):  # a generator body is made afresh for each client
        kwargs = {**kwargs, "content": kwargs["content"]()}
    response = client.request("POST", "/register", **kwargs)
    assert response.status_code == status, response.text
    assert response.headers["content-type"] == "application/json"
    error = response.json()["error"]
    assert set(error) == {"field", "problem", "allowed"}
    assert error["field"] == field
    assert error["problem"] and error["allowed"]


@pytest.mark.parametrize(
    "method, path, status",
    [("GET", "/register", 405), ("GET", "/no-such-route", 404), ("DELETE", "/healthz", 405)],
)
def test_unknown_routes_and_methods_use_the_same_shape(client, method, path, status):
    response = client.request(method, path)
    assert response.status_code == status
    assert response.json()["error"]["field"] == "path"


def test_a_valid_request_still_succeeds_after_the_matrix(client):
    response = client.post("/register", json={"source": cloud(SRC), "target": cloud(TGT)})
    assert response.status_code == 200
    np.testing.assert_allclose(np.asarray(response.json()["transform"]), PAIR.transform, atol=1e-4)


def test_the_matrix_never_reached_the_catch_all_handler(client):
    values = metric_values(client.get("/metrics").text)
    assert metric(values, "ugp_unhandled_errors_total") == 0
    # /readyz answers 503 while the warm-up runs: that is its job, not an error.
    server_errors = [
        labels
        for (name, labels), value in values.items()
        if name == "ugp_http_requests_total"
        and value
        and dict(labels)["status"].startswith("5")
        and dict(labels)["route"] != "/readyz"
    ]
    assert server_errors == []
