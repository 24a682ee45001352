"""The web page's routes in-process (TestClient, fake registrar): GET /, its static files, the
sample pair, and POST /v1/preview's display points and refusals. The page itself runs in a real
browser in test_web_page.py."""

from __future__ import annotations

import re
import threading
from collections.abc import Iterator

import numpy as np
import pytest
from fastapi.testclient import TestClient
from pydantic import SecretStr

from helpers.fake_registrar import FakeRegistrar
from helpers.live_service import kitti_bin, make_pair, metric, metric_values, wait_ready
from service.app import create_app
from service.preview import DISPLAY_LIMIT, decimate
from service.routes.page import STATIC_DIR
from service.schemas import PreviewResponse
from service.settings import Settings
from ugp_core.assets import sample_pair
from ugp_core.config import DEFAULT_ESTIMATOR, ESTIMATORS
from ugp_core.io import encode_points

KEY = "page-test-key"


@pytest.fixture
def client() -> Iterator[TestClient]:
    with TestClient(create_app(Settings(max_points=100_000), FakeRegistrar())) as test_client:
        wait_ready(test_client.get)
        yield test_client


def preview(client: TestClient, name: str, data: bytes, **fields: str):
    return client.post("/v1/preview", files={"cloud": (name, data)}, data=fields)


def test_the_page_offers_every_estimator_and_format_of_ugp_core(client):
    response = client.get("/")
    assert response.status_code == 200
    assert response.headers["content-type"].startswith("text/html")
    page = response.text
    assert re.findall(
        r'<option value="(\w+)"', page.split('id="estimator"')[1].split("</select>")[0]
    ) == list(ESTIMATORS)
    assert f'<option value="{DEFAULT_ESTIMATOR}" selected>' in page
    assert "<!--" not in page and "__" not in page  # every placeholder was filled
    # Every asset the page names is served, and none comes from another host.
    for url in re.findall(r'(?:href|src)="([^"]+)"', page):
        if url.startswith("data:"):
            continue
        assert url.startswith("/static/"), url
        assert client.get(url).status_code == 200, url


def test_every_static_file_is_served_with_its_type_and_nothing_outside(client):
    for path in STATIC_DIR.rglob("*.js"):
        url = "/static/" + path.relative_to(STATIC_DIR).as_posix()
        response = client.get(url)
        assert response.status_code == 200, url
        assert response.headers["content-type"].startswith("text/javascript")
        assert response.content == path.read_bytes()
    assert client.get("/static/vendor/three/LICENSE").text.startswith("The MIT License")
    for url in ("/static/../app.py", "/static/%2e%2e/app.py", "/static/index.html", "/static/x.js"):
        assert client.get(url).status_code == 404, url


def test_the_sample_pair_is_served_as_shipped(client):
    pair = sample_pair()
    body = client.get("/sample/pair.json").json()
    np.testing.assert_array_equal(np.asarray(body["transform"]), pair.transform)
    assert client.get(body["source"]).content == pair.source.read_bytes()
    assert client.get(body["target"]).content == pair.target.read_bytes()


def test_preview_decimates_every_format_to_the_same_points():
    points = make_pair(seed=3, num_points=DISPLAY_LIMIT * 2).source
    with TestClient(create_app(Settings(), FakeRegistrar())) as client:
        wait_ready(client.get)
        answers = {
            fmt: preview(client, f"scan.{fmt}", encode_points(points, fmt)).json()
            for fmt in ("bin", "npy", "pcd", "ply")
        }
    expected = np.round(decimate(points, DISPLAY_LIMIT).astype(np.float64), 3)
    assert len(expected) == DISPLAY_LIMIT  # every 2nd row
    for fmt, body in answers.items():
        PreviewResponse.model_validate(body)  # the documented shape
        assert body["num_points"] == len(points), fmt
        assert body["display_limit"] == DISPLAY_LIMIT
        np.testing.assert_allclose(np.asarray(body["points"]), expected, atol=1e-6, err_msg=fmt)


def test_preview_keeps_a_small_scan_whole(client):
    points = make_pair(seed=4, num_points=50).source
    body = preview(client, "scan.bin", kitti_bin(points)).json()
    assert body["num_points"] == 50
    np.testing.assert_allclose(np.asarray(body["points"]), points, atol=5e-4)


@pytest.mark.parametrize(
    ("name", "data", "fields", "status", "field", "problem"),
    [
        ("scan.bin", b"\x00" * 7, {}, 422, "cloud", "7 bytes"),
        ("scan.xyz", b"\x00" * 16, {}, 422, "cloud", "xyz"),
        ("scan.bin", b"\x00" * 16, {"format": "obj"}, 422, "format", "unknown format 'obj'"),
        ("scan.bin", kitti_bin(np.zeros((3, 3))), {}, 422, "cloud", "too few points: 3"),
        ("scan.bin", kitti_bin(np.zeros((100_001, 3))), {}, 422, "cloud", "declares 100001 points"),
        ("scan.bin", kitti_bin(np.full((20, 3), 2e5)), {}, 422, "cloud", "beyond"),
    ],
    ids=["truncated", "unknown-extension", "unknown-format", "too-few", "too-many", "too-far"],
)
def test_preview_refuses_what_register_refuses(client, name, data, fields, status, field, problem):
    response = preview(client, name, data, **fields)
    assert response.status_code == status
    error = response.json()["error"]
    assert error["field"] == field and problem in error["problem"] and error["allowed"]


def test_preview_names_a_missing_part_an_unknown_field_and_a_wrong_media_type(client):
    unknown = client.post("/v1/preview", files={"other": ("a.bin", b"\x00" * 16)})
    assert unknown.status_code == 422
    assert unknown.json()["error"]["field"] == "other"
    # A form without the file (urlencoded here, as a plain form post would be) is not multipart.
    missing = client.post("/v1/preview", data={"format": "bin"})
    assert missing.status_code == 415
    only_format = client.post(
        "/v1/preview", files={"format": (None, "bin")}
    )  # multipart, a plain field only
    assert only_format.status_code == 422
    assert only_format.json()["error"] == {
        "field": "cloud",
        "problem": "missing file",
        "allowed": "a bin, npy, pcd, ply, las, laz file",
    }
    json_body = client.post("/v1/preview", json={"cloud": []})
    assert json_body.status_code == 415
    assert json_body.json()["error"] == {
        "field": "Content-Type",
        "problem": "unsupported media type 'application/json'",
        "allowed": "multipart/form-data",
    }


def test_preview_is_bounded_by_the_request_size_limit():
    settings = Settings(max_request_bytes=4096)
    with TestClient(create_app(settings, FakeRegistrar())) as client:
        wait_ready(client.get)
        response = preview(client, "scan.bin", kitti_bin(np.zeros((1000, 3))))
    assert response.status_code == 413
    assert response.json()["error"]["field"] == "body"


def test_with_a_key_the_page_stays_public_and_preview_needs_the_key():
    with TestClient(create_app(Settings(api_key=SecretStr(KEY)), FakeRegistrar())) as client:
        wait_ready(client.get)
        for url in ("/", "/static/js/app.js", "/sample/pair.json", "/sample/source.bin"):
            assert client.get(url).status_code == 200, url
        data = kitti_bin(make_pair(seed=5).source)
        refused = preview(client, "scan.bin", data)
        assert refused.status_code == 401
        assert refused.json()["error"]["field"] == "X-API-Key"
        allowed = client.post(
            "/v1/preview", files={"cloud": ("scan.bin", data)}, headers={"X-API-Key": KEY}
        )
        assert allowed.status_code == 200
        values = metric_values(client.get("/metrics", headers={"X-API-Key": KEY}).text)
    # Each page route is its own metrics label, not "unmatched".
    assert metric(values, "ugp_http_requests_total", route="/", method="GET", status="200") == 1
    assert (
        metric(values, "ugp_http_requests_total", route="/v1/preview", method="POST", status="401")
        == 1
    )


def test_preview_answers_503_until_the_model_is_ready():
    release = threading.Event()
    with TestClient(create_app(Settings(), FakeRegistrar(release=release))) as client:
        refused = preview(client, "scan.bin", kitti_bin(make_pair(seed=6).source))
        release.set()
        wait_ready(client.get)
    assert refused.status_code == 503 and refused.headers["Retry-After"].isdigit()
    assert refused.json()["error"]["field"] == "service"
