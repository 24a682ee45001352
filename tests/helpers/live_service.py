"""Shared pieces of the service tests: scan pairs, request bodies, metrics, a live uvicorn.

The service runs tests/helpers/fake_registrar.py, whose Kabsch fit on index-aligned clouds
(target row i ~= T @ source row i, as make_pair builds them) lets every HTTP answer be checked
against the true transform. Holds no tests itself.
"""

from __future__ import annotations

import contextlib
import io
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import httpx
import numpy as np
import uvicorn
from prometheus_client.parser import text_string_to_metric_families

from helpers.fake_registrar import FakeRegistrar
from service.app import create_app
from service.settings import Settings

READY_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class Pair:
    source: np.ndarray  # (N, 3) float32
    target: np.ndarray  # (N, 3) float32, row i = T @ source row i
    transform: np.ndarray  # (4, 4) float64


def make_pair(seed: int, num_points: int = 200) -> Pair:
    rng = np.random.default_rng(seed)
    source = rng.uniform(-20.0, 20.0, size=(num_points, 3)).astype(np.float32)
    yaw = rng.uniform(-np.pi, np.pi)
    transform = np.eye(4)
    transform[:3, :3] = [
        [np.cos(yaw), -np.sin(yaw), 0.0],
        [np.sin(yaw), np.cos(yaw), 0.0],
        [0.0, 0.0, 1.0],
    ]
    transform[:3, 3] = rng.uniform(-5.0, 5.0, size=3)
    target = (source.astype(np.float64) @ transform[:3, :3].T + transform[:3, 3]).astype(np.float32)
    return Pair(source, target, transform)


def json_body(source: np.ndarray, target: np.ndarray, **parameters: Any) -> dict[str, Any]:
    return {
        "source": {"points": source.tolist()},
        "target": {"points": target.tolist()},
        **parameters,
    }


def kitti_bin(points: np.ndarray) -> bytes:
    """KITTI velodyne .bin bytes: float32 x, y, z, intensity rows."""
    return np.hstack([points, np.zeros((len(points), 1))]).astype(np.float32).tobytes()


def npy_bytes(points: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, points.astype(np.float32))
    return buffer.getvalue()


def bin_files(source: np.ndarray, target: np.ndarray) -> dict[str, tuple[str, bytes, str]]:
    return {
        "source": ("000000.bin", kitti_bin(source), "application/octet-stream"),
        "target": ("000001.bin", kitti_bin(target), "application/octet-stream"),
    }


def metric_values(text: str) -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
    """Prometheus text -> {(sample name, sorted labels): value}."""
    values = {}
    for family in text_string_to_metric_families(text):
        for sample in family.samples:
            values[(sample.name, tuple(sorted(sample.labels.items())))] = sample.value
    return values


def metric(values: dict, name: str, **labels: str) -> float:
    return values.get((name, tuple(sorted(labels.items()))), 0.0)


def wait_ready(get: Any, timeout_s: float = READY_TIMEOUT_S) -> None:
    """Poll GET /readyz through `get(path)` until it answers 200."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if get("/readyz").status_code == 200:
            return
        time.sleep(0.01)
    raise AssertionError("service did not become ready")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@dataclass
class LiveServer:
    url: str
    registrar: FakeRegistrar
    app: Any
    client: httpx.Client = field(repr=False)


@contextlib.contextmanager
def live_server(
    settings: Settings | None = None, registrar: FakeRegistrar | None = None
) -> Iterator[LiveServer]:
    """A real uvicorn serving create_app(settings, registrar) on 127.0.0.1 at a free port, in a
    thread."""
    registrar = registrar or FakeRegistrar()
    app = create_app(settings or Settings(), registrar)
    port = free_port()
    server = uvicorn.Server(
        uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="on")
    )
    thread = threading.Thread(target=server.run, name="uvicorn-test", daemon=True)
    thread.start()
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not server.started:
            if time.monotonic() > deadline or not thread.is_alive():
                raise AssertionError("uvicorn did not start")
            time.sleep(0.01)
        with httpx.Client(base_url=url, timeout=30.0) as client:
            wait_ready(client.get)
            yield LiveServer(url=url, registrar=registrar, app=app, client=client)
    finally:
        server.should_exit = True
        thread.join(timeout=10.0)


@dataclass
class ServedProcess:
    process: subprocess.Popen
    client: httpx.Client = field(repr=False)


@contextlib.contextmanager
def served_process(
    env: dict[str, str] | None = None, timeout_s: float = 60.0
) -> Iterator[ServedProcess]:
    """`ugp serve` (the real model) in its own process on 127.0.0.1 at a free port, once ready.

    The service's settings are the defaults plus `env`: UGP_* variables of the test's own
    environment are not passed on. For what only a separate process shows (its RSS)."""
    port = free_port()
    clean = {key: value for key, value in os.environ.items() if not key.startswith("UGP_")}
    command = [sys.executable, "-m", "ugp_core.cli", "serve", "--host", "127.0.0.1"]
    process = subprocess.Popen(
        [*command, "--port", str(port), "--log-level", "warning"],
        env={**clean, **(env or {})},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=timeout_s) as client:
            deadline = time.monotonic() + timeout_s
            while process.poll() is None and time.monotonic() < deadline:
                with contextlib.suppress(httpx.TransportError):
                    if client.get("/readyz").status_code == 200:
                        yield ServedProcess(process, client)
                        return
                time.sleep(0.1)
            raise AssertionError(f"ugp serve did not become ready (exit code {process.poll()})")
    finally:
        process.terminate()
        process.wait(timeout=30)
