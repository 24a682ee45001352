"""Soak test of `ugp serve` (real model, default settings) under valid and hostile requests.

Phase 1 sends the worst request of each hostile kind alone and records its status, time and
the server's peak RSS (sampled every 20 ms) and RSS once idle again. Phase 2 runs 8 clients
on loopback for --duration seconds (bounded by --max-requests too) mixing valid pairs, whose
answers are checked against the known motion, with every hostile kind. Writes a JSON report.

    PYTHONPATH=$PWD python -m bench.soak_service --duration 600 --out bench/soak_service.json
"""

from __future__ import annotations

import argparse
import json
import os
import random
import socket
import struct
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import httpx
import numpy as np
import psutil

from ugp_core.io import encode_points, read_points

SAMPLE = Path(__file__).resolve().parents[1] / "ugp_core" / "assets" / "sample"
MIB = 1024 * 1024
CLIENTS = 8
DEFAULT_ENCODER_MEMORY_MB = 768  # service.settings default
LAS_LEGACY_COUNT_OFFSET = 107


def _lattice(cells: tuple[int, int, int], per_cell: int, seed: int) -> np.ndarray:
    """per_cell points in each cell of a grid of 4.8 m cells (the coarse voxel): one
    superpoint per cell."""
    grid = np.stack(np.meshgrid(*[(np.arange(n) + 0.5) * 4.8 for n in cells], indexing="ij"), -1)
    rng = np.random.default_rng(seed)
    centres = grid.reshape(-1, 3)[:, None, :]
    jitter = rng.uniform(-1.8, 1.8, size=(centres.shape[0], per_cell, 3))
    return (centres + jitter).reshape(-1, 3).astype(np.float32)


def _las_count(fmt: str, count: int) -> bytes:
    data = bytearray(encode_points(np.arange(30, dtype=np.float32).reshape(10, 3), fmt))
    struct.pack_into("<I", data, LAS_LEGACY_COUNT_OFFSET, count)
    return bytes(data)


def _pcd_compressed(points: int, stream: bytes, raw: int) -> bytes:
    header = (
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {points}\nHEIGHT 1\nPOINTS {points}\nDATA binary_compressed\n"
    ).encode()
    return header + struct.pack("<II", len(stream), raw) + stream


def _ply_list_vertex(count: int) -> bytes:
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {count}\nproperty float x\nproperty float y\nproperty float z\n"
        "property list uchar int extra\nend_header\n"
    )
    return header.encode() + struct.pack("<fffB", 1, 2, 3, 0)


def _npy_header(rows: int) -> bytes:
    import io

    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buffer, {"descr": "<f4", "fortran_order": False, "shape": (rows, 3)}
    )
    return buffer.getvalue()


def _json_cloud_pair(source: np.ndarray, target: np.ndarray) -> bytes:
    return json.dumps(
        {"source": {"points": source.tolist()}, "target": {"points": target.tolist()}}
    ).encode()


def hostile_requests() -> dict[str, dict]:
    """Kind -> request (files or raw JSON content). Each is the worst of its kind."""
    # 500k zero points as LZF back-references within the limits: the slowest decode allowed.
    lzf_stream = b"\x02\x00\x00\x00" + b"\x20\x00" * 1_999_999
    rng = np.random.default_rng(5)
    ascii_cloud = rng.uniform((-50, -50, 0), (50, 50, 8), size=(500_000, 3)).astype(np.float32)
    ascii_ply = encode_points(ascii_cloud, "ply", encoding="ascii")
    bombs = {
        "npy_shape_1e12": ("npy", _npy_header(10**12)),
        "ply_list_vertex_1e26": ("ply", _ply_list_vertex(10**26)),
        "las_count_4294967295": ("las", _las_count("las", 4294967295)),
        "laz_count_5e6": ("laz", _las_count("laz", 5_000_000)),
        "pcd_compressed_1e8": (
            "pcd",
            _pcd_compressed(10**8, b"\x00a" + b"\xe0\xff\x00" * 50, 12 * 10**8),
        ),
        "pcd_lzf_backrefs_500k": ("pcd", _pcd_compressed(500_000, lzf_stream, 6_000_000)),
        "ply_ascii_21mb": ("ply", ascii_ply),
    }
    requests = {
        # The same file twice: both are decoded, then refused as identical (or at the header).
        kind: {"files": {"source": (f"a.{fmt}", data), "target": (f"b.{fmt}", data)}}
        for kind, (fmt, data) in bombs.items()
    }
    # The most rows a JSON body may carry (UGP_MAX_POINTS per cloud): decoded in full, then refused
    # for its superpoints; about 30 MB.
    at_limit = np.round(ascii_cloud.astype(np.float64), 2)
    requests["json_rows_at_limit"] = {"content": _json_cloud_pair(at_limit, at_limit + 0.5)}
    requests["json_64mb_rows"] = {
        "content": b'{"source": {"points": [' + b"[0,0,0]," * 8_000_000 + b"[0,0,0]]}}"
    }
    for side in (12, 15):
        # The review's case: one point per node of a lattice 5 m apart (1728 / 3375 points).
        axis = np.arange(side) * 5.0
        grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
        requests[f"lattice_{side}"] = {"content": _json_cloud_pair(grid, grid + 0.5)}
    requests["largest_accepted_clouds"] = {"content": _json_cloud_pair(*_largest_accepted_pair())}
    return requests


def _largest_accepted_pair() -> tuple[np.ndarray, np.ndarray]:
    """Two lattice clouds each forming as many superpoints as the default encoder memory
    estimate admits (both are encoded at once: the worst request that reaches the encoder)."""
    from ugp_core.pipeline import Registrar
    from ugp_core.pipeline.onnx_encoder import encoder_memory_estimate
    from ugp_core.preprocess import preprocess_cloud

    config = Registrar(num_threads=1).config.preprocess
    for cells in ((9, 9, 10), (9, 9, 9), (8, 9, 9), (8, 8, 9), (8, 8, 8), (7, 8, 8), (7, 7, 8)):
        pair = (_lattice(cells, 40, 1), _lattice(cells, 40, 2))
        inputs = [preprocess_cloud(cloud, config) for cloud in pair]
        if max(encoder_memory_estimate(i) for i in inputs) <= DEFAULT_ENCODER_MEMORY_MB * MIB:
            counts = [i.superpoints.shape[0] for i in inputs]
            print(f"largest accepted clouds: cells {cells}, superpoints {counts}", flush=True)
            return pair
    raise RuntimeError("no lattice under the encoder memory bound")


class ValidPairs:
    """The bundled sample pair with a random extra motion on the target; the answer is known."""

    def __init__(self) -> None:
        self.source = read_points(SAMPLE / "source.bin")
        self.target = read_points(SAMPLE / "target.bin")
        self.transform = np.asarray(json.loads((SAMPLE / "pair.json").read_text())["transform"])

    def make(self, rng: random.Random) -> tuple[dict, np.ndarray]:
        yaw = np.deg2rad(rng.uniform(-15, 15))
        motion = np.eye(4)
        motion[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        motion[:3, 3] = [rng.uniform(-2, 2), rng.uniform(-2, 2), 0.0]
        target = (self.target @ motion[:3, :3].T + motion[:3, 3]).astype(np.float32)
        files = {
            "source": ("s.bin", encode_points(self.source, "bin")),
            "target": ("t.bin", encode_points(target, "bin")),
        }
        return {"files": files}, motion @ self.transform


def pose_error(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    delta = np.linalg.inv(truth) @ estimate
    angle = np.degrees(np.arccos(np.clip((np.trace(delta[:3, :3]) - 1) / 2, -1, 1)))
    return float(angle), float(np.linalg.norm(delta[:3, 3]))


class RssMonitor(threading.Thread):
    def __init__(self, pid: int) -> None:
        super().__init__(daemon=True)
        self.process = psutil.Process(pid)
        self.peak = 0
        self.stop = threading.Event()

    def current(self) -> int:
        return self.process.memory_info().rss

    def reset(self) -> None:
        self.peak = self.current()

    def run(self) -> None:
        while not self.stop.is_set():
            try:
                self.peak = max(self.peak, self.current())
            except psutil.NoSuchProcess:
                return
            time.sleep(0.02)


def send(client: httpx.Client, request: dict) -> httpx.Response:
    if "files" in request:
        return client.post("/register", files=request["files"])
    return client.post(
        "/register", content=request["content"], headers={"content-type": "application/json"}
    )


def raw_socket_kind(port: int, kind: str) -> int:
    """'stalled' (headers and '{', then silence: the server times it out), 'disconnect'
    (half a body, then close), 'invented_method': the status, or 0 when none came."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=60)
    try:
        if kind == "invented_method":
            name = "X" + "".join(random.choices("ABCDEFGH", k=200))
            sock.sendall(f"{name} /register HTTP/1.1\r\nHost: x\r\n\r\n".encode())
        else:
            sock.sendall(
                b"POST /register HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                b"Content-Length: 100000\r\n\r\n{"
            )
            if kind == "disconnect":
                return 0
        reply = sock.recv(4096)
        return int(reply.split(b" ", 2)[1]) if reply else 0
    finally:
        sock.close()


def cache_mb(client: httpx.Client) -> int:
    """MiB of encodings the service's cache holds (by design, not a leak)."""
    for line in client.get("/metrics").text.splitlines():
        if line.startswith("ugp_encoding_cache_bytes "):
            return round(float(line.split()[1]) / MIB)
    return 0


def wait_idle(monitor: RssMonitor, seconds: float = 3.0) -> int:
    time.sleep(seconds)
    return monitor.current()


def start_server(port: int, env: dict[str, str]) -> subprocess.Popen:
    command = [
        sys.executable,
        "-m",
        "ugp_core.cli",
        "serve",
        "--host",
        "127.0.0.1",
        "--port",
        str(port),
    ]
    return subprocess.Popen(
        command, env={**os.environ, **env}, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )


def wait_ready(client: httpx.Client, timeout_s: float = 180.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if client.get("/readyz").status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.5)
    raise RuntimeError("server did not become ready")


def worst_case_phase(client: httpx.Client, monitor: RssMonitor, port: int) -> dict:
    results = {}
    for kind, request in hostile_requests().items():
        idle = wait_idle(monitor, 1.0)
        monitor.reset()
        start = time.perf_counter()
        answer = send(client, request)
        elapsed = time.perf_counter() - start
        after = wait_idle(monitor)
        results[kind] = {
            "status": answer.status_code,
            "seconds": round(elapsed, 2),
            "idle_rss_mb": round(idle / MIB),
            "peak_rss_mb": round(monitor.peak / MIB),
            "rss_after_mb": round(after / MIB),
            "problem": answer.json().get("error", {}).get("problem", "")[:120]
            if answer.status_code != 200
            else "",
        }
        print(kind, results[kind], flush=True)
    for kind in ("stalled", "disconnect", "invented_method"):
        idle = wait_idle(monitor, 1.0)
        monitor.reset()
        start = time.perf_counter()
        status = raw_socket_kind(port, kind)
        results[kind] = {
            "status": status,
            "seconds": round(time.perf_counter() - start, 2),
            "idle_rss_mb": round(idle / MIB),
            "peak_rss_mb": round(monitor.peak / MIB),
            "rss_after_mb": round(wait_idle(monitor) / MIB),
        }
        print(kind, results[kind], flush=True)
    return results


def soak_phase(url: str, port: int, duration_s: float, max_requests: int) -> dict:
    pairs = ValidPairs()
    hostile = hostile_requests()
    statuses: Counter[str] = Counter()
    wrong: list[dict] = []
    lock = threading.Lock()
    deadline = time.monotonic() + duration_s
    sent = [0]

    def client_loop(seed: int) -> None:
        rng = random.Random(seed)
        with httpx.Client(base_url=url, timeout=120.0) as client:
            while time.monotonic() < deadline:
                with lock:
                    if sent[0] >= max_requests:
                        return
                    sent[0] += 1
                roll = rng.random()
                if roll < 0.4:
                    request, truth = pairs.make(rng)
                    answer = send(client, request)
                    kind = "valid"
                    if answer.status_code == 200:
                        rre, rte = pose_error(np.asarray(answer.json()["transform"]), truth)
                        if rre > 5.0 or rte > 2.0:
                            with lock:
                                wrong.append({"rre_deg": rre, "rte_m": rte})
                    status = answer.status_code
                elif roll < 0.5:
                    kind = rng.choice(["stalled", "disconnect", "invented_method"])
                    status = raw_socket_kind(port, kind)
                else:
                    kind = rng.choice(sorted(hostile))
                    status = send(client, hostile[kind]).status_code
                with lock:
                    statuses[f"{kind}:{status}"] += 1

    threads = [threading.Thread(target=client_loop, args=(seed,)) for seed in range(CLIENTS)]
    start = time.monotonic()
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return {
        "seconds": round(time.monotonic() - start),
        "requests": sum(statuses.values()),
        "statuses": dict(sorted(statuses.items())),
        "server_errors": sum(n for key, n in statuses.items() if key.split(":")[1].startswith("5")),
        "wrong_valid_answers": wrong,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=600.0, help="soak seconds")
    parser.add_argument("--max-requests", type=int, default=20_000)
    parser.add_argument("--port", type=int, default=18765)
    parser.add_argument("--out", type=Path, default=Path("bench/soak_service.json"))
    args = parser.parse_args()
    # Default settings, except a queue deep enough for 8 clients (each holds one request), so
    # that the soak measures hostile input rather than the intended 503s of a full queue.
    env = {"UGP_MAX_QUEUED_REQUESTS": "8", "UGP_QUEUE_WAIT_LIMIT_S": "120"}
    server = start_server(args.port, env)
    url = f"http://127.0.0.1:{args.port}"
    report: dict = {"settings": env, "clients": CLIENTS}
    try:
        with httpx.Client(base_url=url, timeout=180.0) as client:
            wait_ready(client)
            monitor = RssMonitor(server.pid)
            monitor.start()
            report["idle_rss_mb"] = round(wait_idle(monitor) / MIB)
            report["worst_case"] = worst_case_phase(client, monitor, args.port)
            monitor.reset()
            report["soak"] = soak_phase(url, args.port, args.duration, args.max_requests)
            report["soak"]["peak_rss_mb"] = round(monitor.peak / MIB)
            report["soak"]["rss_after_mb"] = round(wait_idle(monitor, 35.0) / MIB)
            report["soak"]["cache_mb_after"] = cache_mb(client)
            report["server_alive"] = server.poll() is None
            monitor.stop.set()
    finally:
        server.terminate()
        server.wait(timeout=30)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps({k: v for k, v in report.items() if k != "worst_case"}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
