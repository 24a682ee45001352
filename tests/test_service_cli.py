"""`ugp serve` starts uvicorn on the service factory and honours --host/--port/--model."""

from __future__ import annotations

import subprocess
import sys
import time

import httpx

from helpers.live_service import free_port

STARTUP_TIMEOUT_S = 30.0


def test_ugp_serve_runs_the_app_and_reports_a_model_that_cannot_load(tmp_path):
    port = free_port()
    missing = tmp_path / "missing.onnx"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ugp_core.cli",
            "serve",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--model",
            str(missing),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        health = None
        while time.monotonic() < deadline and process.poll() is None:
            try:
                health = httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=2.0)
                if health.status_code == 503:
                    break
            except httpx.TransportError:
                pass
            time.sleep(0.1)
        assert health is not None and health.status_code == 503, (
            "ugp serve never reported the failed model load"
        )
        assert health.json()["error"]["problem"].startswith("model load or warm-up failed")
        ready = httpx.get(f"http://127.0.0.1:{port}/readyz", timeout=2.0)
        assert ready.status_code == 503 and ready.json()["ready"] is False
    finally:
        process.terminate()
        process.wait(timeout=10)
