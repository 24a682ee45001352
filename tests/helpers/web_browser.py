"""Pieces of the browser tests (test_web_page.py): `ugp serve` on loopback with the bundled model,
and a headless Debian Chromium driven by selenium. Holds no tests.

Chromium and its driver come from Debian (`apt-get install chromium chromium-driver`, which
`make setup-dev` runs); without them the tests skip, and fail under CI=true (tests/ci_guard.py).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx

from helpers.ci_guard import require_module, skip_outside_ci
from helpers.live_service import free_port

# Loading the model and its warm-up registration on a busy 2-core machine.
SERVE_READY_TIMEOUT_S = 180.0
WINDOW_SIZE = (1400, 900)
CHROMIUM_FLAGS = (
    "--headless=new",
    "--no-sandbox",  # CI runs as root, where Chromium's sandbox cannot start
    "--disable-dev-shm-usage",
    # WebGL without a GPU: SwiftShader, which recent Chromium enables only when asked.
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    f"--window-size={WINDOW_SIZE[0]},{WINDOW_SIZE[1]}",
)


@contextlib.contextmanager
def ugp_serve(api_key: str | None = None) -> Iterator[str]:
    """`ugp serve` (this interpreter, bundled model) on 127.0.0.1 at a free port; yields its URL."""
    port = free_port()
    env = {**os.environ, "UGP_API_KEY": api_key or ""}  # empty: no key (Settings ignores it)
    env.pop("UGP_MODEL_PATH", None)
    process = subprocess.Popen(
        [sys.executable, "-m", "ugp_core.cli", "serve", "--port", str(port)]
        + ["--log-level", "warning"],
        env=env,
    )
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + SERVE_READY_TIMEOUT_S
        while True:
            if process.poll() is not None:
                raise AssertionError(f"ugp serve exited with {process.returncode}")
            with contextlib.suppress(httpx.TransportError):
                if httpx.get(f"{url}/readyz", timeout=5.0).status_code == 200:
                    break
            if time.monotonic() > deadline:
                raise AssertionError("ugp serve did not become ready")
            time.sleep(0.2)
        yield url
    finally:
        process.terminate()
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def chromium(download_dir: Path) -> Any:
    """A selenium webdriver.Chrome on Debian's headless Chromium, saving downloads to download_dir.

    Browser console messages are kept for `console_errors`.
    """
    webdriver = require_module("selenium.webdriver")
    binary, driver = shutil.which("chromium"), shutil.which("chromedriver")
    if binary is None or driver is None:
        skip_outside_ci(
            "needs Debian's chromium and chromium-driver (apt-get install chromium chromium-driver)"
        )
    options = webdriver.ChromeOptions()
    options.binary_location = binary
    for flag in CHROMIUM_FLAGS:
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    options.add_experimental_option(
        "prefs",
        {"download.default_directory": str(download_dir), "download.prompt_for_download": False},
    )
    # The driver path is given, so selenium never tries to fetch a driver of its own.
    return webdriver.Chrome(
        options=options, service=webdriver.ChromeService(executable_path=driver)
    )


def console_errors(browser: Any) -> list[str]:
    """Console errors, uncaught exceptions and failed loads since the last call."""
    return [entry["message"] for entry in browser.get_log("browser") if entry["level"] == "SEVERE"]


def wait_for(browser: Any, condition: Any, timeout_s: float, what: str) -> Any:
    """condition(browser)'s first truthy value within timeout_s, else fail naming `what`."""
    from selenium.common.exceptions import TimeoutException
    from selenium.webdriver.support.ui import WebDriverWait

    try:
        return WebDriverWait(browser, timeout_s, poll_frequency=0.1).until(condition)
    except TimeoutException:
        raise AssertionError(
            f"timed out after {timeout_s} s waiting for {what}; console: {console_errors(browser)}"
        ) from None
