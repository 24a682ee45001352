"""The web page at / in a real headless Chromium (selenium), against `ugp serve` on loopback with
the bundled model: it loads cleanly, registers the sample pair exactly as the API does, shows a
corrupt file's 4xx, a busy service's 503, and works with an API key.

`UGP_WEB_SCREENSHOT=docs/web_page.png python -m pytest tests/test_web_page.py -k sample` also
saves the README's screenshot of the registered sample pair.
"""

from __future__ import annotations

import io
import json
import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from helpers.ci_guard import require_module
from helpers.fake_registrar import FakeRegistrar
from helpers.live_service import bin_files, live_server, make_pair
from helpers.web_browser import chromium, console_errors, ugp_serve, wait_for
from service.settings import Settings
from ugp_core.assets import sample_pair
from ugp_core.io import encode_points, read_points

# A real browser and `ugp serve` with the real model: minutes, not seconds.
pytestmark = pytest.mark.slow

By = require_module("selenium.webdriver.common.by").By
Image = require_module("PIL.Image")

REGISTER_TIMEOUT_S = 240.0  # a cold registration of the sample pair on a busy 2-core machine
PAGE_TIMEOUT_S = 30.0
KEY = "web-test-key"
SCREENSHOT_ENV = "UGP_WEB_SCREENSHOT"
SCREENSHOT_HEIGHT = 1250
# The page's colours (service/static/js/view.js) and how near a pixel must be to count as one.
SOURCE_RGB = (242, 142, 43)
TARGET_RGB = (78, 121, 167)
INLIER_RGB = (89, 161, 79)
COLOUR_TOLERANCE = 30


@pytest.fixture(scope="module")
def browser(tmp_path_factory) -> Iterator[Any]:
    downloads = tmp_path_factory.mktemp("downloads")
    driver = chromium(downloads)
    driver.download_dir = downloads
    try:
        yield driver
    finally:
        driver.quit()


@pytest.fixture(scope="module")
def server(browser) -> Iterator[str]:
    with ugp_serve() as url:
        yield url


def open_page(browser: Any, url: str) -> None:
    console_errors(browser)  # drop what an earlier test left, so checks see this page's only
    browser.get(f"{url}/")
    wait_for(
        browser,
        lambda b: b.execute_script("return document.body.dataset.ready === 'true'"),
        PAGE_TIMEOUT_S,
        "the page's scripts",
    )


def text(browser: Any, element_id: str) -> str:
    return browser.find_element(By.ID, element_id).text


def visible(browser: Any, element_id: str) -> bool:
    return browser.find_element(By.ID, element_id).is_displayed()


def pick(browser: Any, part: str, path: Path) -> None:
    browser.find_element(By.ID, f"file-{part}").send_keys(str(path))


def wait_status(browser: Any, part: str, needle: str) -> str:
    return wait_for(
        browser,
        lambda b: needle in text(b, f"status-{part}") and text(b, f"status-{part}"),
        PAGE_TIMEOUT_S,
        f"{part} status with {needle!r}",
    )


def load_sample(browser: Any) -> None:
    browser.find_element(By.ID, "load-sample").click()
    for part in ("source", "target"):
        wait_status(browser, part, "points")


def click_register(browser: Any) -> str:
    """Click Register and wait for the answer or an error; returns which one came."""
    wait_for(browser, lambda b: b.find_element(By.ID, "register").is_enabled(), 10, "Register")
    browser.find_element(By.ID, "register").click()
    return wait_for(
        browser,
        lambda b: (
            ("answer" if visible(b, "answer") else None)
            or ("error" if visible(b, "error") else None)
        ),
        REGISTER_TIMEOUT_S,
        "the registration's answer",
    )


def page_answer(browser: Any) -> dict:
    raw = browser.execute_script("return document.getElementById('answer-json').textContent")
    return json.loads(raw)


def canvas_pixels(browser: Any) -> np.ndarray:
    """(H, W, 3) uint8 of the 3D view as it is on screen."""
    png = browser.find_element(By.CSS_SELECTOR, "#canvas-holder canvas").screenshot_as_png
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def count_colour(pixels: np.ndarray, rgb: tuple[int, int, int]) -> int:
    distance = np.abs(pixels.astype(int) - np.asarray(rgb)).max(axis=-1)
    return int((distance <= COLOUR_TOLERANCE).sum())


def api_register(url: str, files: dict, **fields: str) -> httpx.Response:
    form = {"estimator": "ransac", "return_correspondences": "false", **fields}
    return httpx.post(f"{url}/register", files=files, data=form, timeout=REGISTER_TIMEOUT_S)


def sample_files() -> dict[str, tuple[str, bytes]]:
    pair = sample_pair()
    return {
        "source": ("sample-source.bin", pair.source.read_bytes()),
        "target": ("sample-target.bin", pair.target.read_bytes()),
    }


def save_screenshot(browser: Any, path: Path) -> None:
    """The whole page (a window tall enough for the answer), then the test's window size again."""
    size = browser.get_window_size()
    canvas_height = "return document.querySelector('#canvas-holder canvas').height"
    before = browser.execute_script(canvas_height)
    browser.set_window_size(size["width"], SCREENSHOT_HEIGHT)
    # The view resizes and re-renders from its resize observer.
    wait_for(browser, lambda b: b.execute_script(canvas_height) != before, 10, "the resize")
    browser.save_screenshot(str(path))
    browser.set_window_size(size["width"], size["height"])


def rotation_degrees(a: np.ndarray, b: np.ndarray) -> float:
    cosine = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(cosine, -1, 1))))


def test_the_page_loads_with_its_3d_view_and_no_console_errors(browser, server):
    open_page(browser, server)
    assert browser.title == "UGP registration"
    assert browser.find_elements(By.CSS_SELECTOR, "#canvas-holder canvas")  # WebGL started
    assert not browser.find_elements(By.CSS_SELECTOR, "#canvas-holder .notice")
    assert console_errors(browser) == []


def test_registers_the_sample_pair_exactly_as_the_api_does(browser, server):
    open_page(browser, server)
    load_sample(browser)
    before = canvas_pixels(browser)
    assert count_colour(before, SOURCE_RGB) > 500 and count_colour(before, TARGET_RGB) > 500
    browser.find_element(By.ID, "return-correspondences").click()
    assert click_register(browser) == "answer"
    shown = page_answer(browser)
    api = api_register(server, sample_files(), return_correspondences="true").json()

    np.testing.assert_allclose(shown["transform"], api["transform"], rtol=0, atol=1e-9)
    assert (shown["ok"], shown["confidence"], shown["inliers"]) == (
        api["ok"],
        api["confidence"],
        api["inliers"],
    )
    assert shown["estimator"] == api["estimator"] == "ransac"
    assert text(browser, "answer-ok") == ("yes" if api["ok"] else "no")
    assert text(browser, "answer-confidence") == f"{api['confidence']:.3f}"
    assert text(browser, "answer-estimator") == "ransac"
    cells = [cell.text for cell in browser.find_elements(By.CSS_SELECTOR, "#transform td")]
    assert cells == [f"{value + 0.0:.4f}" for row in api["transform"] for value in row]
    truth = sample_pair().transform
    degrees = rotation_degrees(np.asarray(api["transform"]), truth)
    assert f"rotation {degrees:.3f}°" in text(browser, "answer-truth")

    # The view switched to "after"; both clouds and the inlier lines are drawn.
    assert browser.find_element(By.ID, "show-after").is_selected()
    browser.find_element(By.ID, "show-correspondences").click()
    after = canvas_pixels(browser)
    assert count_colour(after, SOURCE_RGB) > 500 and count_colour(after, TARGET_RGB) > 500
    assert count_colour(after, INLIER_RGB) > 100
    browser.find_element(By.ID, "show-correspondences").click()
    if os.environ.get(SCREENSHOT_ENV):
        save_screenshot(browser, Path(os.environ[SCREENSHOT_ENV]))
    browser.find_element(By.CSS_SELECTOR, "#colour-by option[value=height]").click()
    by_height = canvas_pixels(browser)
    assert count_colour(by_height, SOURCE_RGB) < count_colour(after, SOURCE_RGB) / 20

    browser.find_element(By.ID, "download").click()
    saved = browser.download_dir / "registration.json"
    wait_for(browser, lambda b: saved.exists() and saved.stat().st_size > 0, 10, "the download")
    assert json.loads(saved.read_text()) == shown
    assert console_errors(browser) == []


def test_a_corrupt_file_shows_the_services_4xx(browser, server, tmp_path):
    corrupt = tmp_path / "corrupt.bin"
    corrupt.write_bytes(b"\x00" * 7)
    target = sample_pair().target
    open_page(browser, server)
    pick(browser, "source", corrupt)
    pick(browser, "target", target)
    status = wait_status(browser, "source", "allowed")  # the service's preview refusal
    assert "bad" in browser.find_element(By.ID, "status-source").get_attribute("class")
    assert click_register(browser) == "error"
    api = api_register(
        server,
        {
            "source": ("corrupt.bin", corrupt.read_bytes()),
            "target": ("target.bin", target.read_bytes()),
        },
    )
    assert api.status_code == 422
    error = api.json()["error"]
    shown = {
        name: browser.find_element(By.CSS_SELECTOR, f"#error .error-{name}").text
        for name in ("field", "problem", "allowed")
    }
    assert shown == error
    assert text(browser, "error").startswith("HTTP 422")
    assert error["problem"].split(":")[0] in status or error["allowed"] in status
    assert not visible(browser, "answer")


def test_a_pcd_file_is_shown_through_the_services_reader(browser, server, tmp_path):
    points = read_points(sample_pair().source)
    scan = tmp_path / "scan.pcd"
    scan.write_bytes(encode_points(points, "pcd", data="binary_compressed"))
    open_page(browser, server)
    pick(browser, "source", scan)
    wait_status(browser, "source", f"{len(points):,} points")
    assert count_colour(canvas_pixels(browser), SOURCE_RGB) > 500
    assert console_errors(browser) == []


def test_a_busy_service_says_busy_retry(browser):
    # One inference slot, no queue, a slow fake registrar: a second request is refused with 503.
    settings = Settings(max_concurrent_inferences=1, max_queued_requests=0)
    with live_server(settings, FakeRegistrar(encode_delay_s=3.0)) as live:
        open_page(browser, live.url)
        load_sample(browser)
        pair = make_pair(seed=11)
        blocker = threading.Thread(
            target=live.client.post,
            args=("/register",),
            kwargs={"files": bin_files(pair.source, pair.target)},
        )
        blocker.start()
        deadline = time.monotonic() + 5
        while live.registrar.encode_calls == 0:
            assert time.monotonic() < deadline, "the blocking request did not start"
            time.sleep(0.01)
        assert click_register(browser) == "error"
        blocker.join()
    assert "busy, retry" in text(browser, "error")


def test_the_key_field_sends_the_api_key(browser):
    with ugp_serve(api_key=KEY) as url:
        open_page(browser, url)
        load_sample(browser)
        assert click_register(browser) == "error"
        assert text(browser, "error").startswith("HTTP 401")
        assert (
            browser.find_element(By.CSS_SELECTOR, "#error .error-problem").text == "missing API key"
        )
        key = browser.find_element(By.ID, "api-key")
        key.send_keys("not-the-key")
        assert click_register(browser) == "error"
        assert (
            browser.find_element(By.CSS_SELECTOR, "#error .error-problem").text == "wrong API key"
        )
        key.clear()
        key.send_keys(KEY)
        assert click_register(browser) == "answer"
        assert text(browser, "answer-ok") in ("yes", "no")
        # Kept in this tab only: a reload still has it.
        open_page(browser, url)
        assert browser.find_element(By.ID, "api-key").get_attribute("value") == KEY
