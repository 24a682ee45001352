"""Load test of the HTTP service on loopback: N concurrent clients for a fixed time.

Not a unit test.

Run: .venv/bin/python -m bench.load_test [--clients 16] [--duration 30] [--pairs 6]
                                        [--max-concurrent 1] [--max-queued 2] [--cache-mb 0]

Starts `ugp serve` (bundled model, or --model) on 127.0.0.1 at a free port as a subprocess,
simulates 64-beam pairs about --distance metres apart (ugp_core.data simulator, open3d), takes a
reference answer per pair with one serial request each, then lets every client post its pairs
(multipart .bin, round-robin from its own offset) until the time is up, honouring Retry-After on
503. Bounded: fixed duration, per-request timeout, only 127.0.0.1.

Checks: every response is 200 or 503; every 200 carries the transform of its own pair (equal to
that pair's reference within --tolerance, so answers cannot have been mixed up). Reports
throughput, p50/p95 latency of the 200s, the 503 count and latency, registration recall of the
200s against ground truth, the server's peak RSS (VmHWM) and its cache counters. Exit code 1 if a
check fails. With --cache-mb 0 (the default) every request encodes both scans: the worst case.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import numpy as np

from ugp_core.metrics import is_registered, relative_rotation_error, relative_translation_error

LOOPBACK = "127.0.0.1"
READY_TIMEOUT_S = 300.0  # model load + warm-up on a loaded 2-core box
REQUEST_TIMEOUT_S = 120.0
MAX_RETRY_AFTER_S = 5.0  # cap on a 503's Retry-After, so the run keeps its duration


@dataclass(frozen=True)
class Pair:
    source_bin: bytes  # KITTI .bin bytes
    target_bin: bytes
    transform: np.ndarray  # (4, 4) float64 ground truth, target ~= T @ source


@dataclass
class Outcome:
    latencies_200: list[float] = field(default_factory=list)
    latencies_503: list[float] = field(default_factory=list)
    other_statuses: list[int] = field(default_factory=list)
    mixed_up: int = 0
    registered: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)


def simulated_pairs(num_pairs: int, distance: float, seed: int) -> list[Pair]:
    """`num_pairs` 64-beam pairs from one simulated urban drive, frames about `distance` m apart."""
    from ugp_core.data import make_pair_indices, relative_transform
    from ugp_core.data.sequence import SimulatedDrive, SimulationSpec

    # Planning is cheap and only the paired frames are ray-cast: plan for slow driving
    # (0.4 m a frame at 10 Hz) so the drive surely holds num_pairs pairs.
    frames_per_pair = int(distance / 0.4) + 1
    drive = SimulatedDrive(
        SimulationSpec(
            style="urban", sensor="hdl64", num_frames=num_pairs * frames_per_pair, seed=seed
        )
    )
    indices = make_pair_indices(drive.poses, distance)[:num_pairs]
    if len(indices) < num_pairs:
        raise SystemExit(
            f"the simulated drive gave {len(indices)} pairs at {distance} m, wanted {num_pairs}"
        )
    pairs = []
    for i, j in indices:
        source, target = drive.scan(i).xyzi(), drive.scan(j).xyzi()
        pairs.append(
            Pair(
                source_bin=source.astype(np.float32).tobytes(),
                target_bin=target.astype(np.float32).tobytes(),
                transform=relative_transform(drive.poses[i], drive.poses[j]),
            )
        )
    return pairs


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind((LOOPBACK, 0))
        return int(sock.getsockname()[1])


def start_server(args: argparse.Namespace, port: int) -> subprocess.Popen:
    env = dict(
        os.environ,
        UGP_MAX_CONCURRENT_INFERENCES=str(args.max_concurrent),
        UGP_MAX_QUEUED_REQUESTS=str(args.max_queued),
        UGP_QUEUE_WAIT_LIMIT_S=str(args.queue_wait),
        UGP_CACHE_MEMORY_MB=str(args.cache_mb),
    )
    command = [
        sys.executable,
        "-m",
        "ugp_core.cli",
        "serve",
        "--host",
        LOOPBACK,
        "--port",
        str(port),
        "--log-level",
        "warning",
    ]
    if args.model:
        command += ["--model", str(args.model)]
    return subprocess.Popen(command, env=env)


def wait_ready(url: str, process: subprocess.Popen) -> None:
    deadline = time.monotonic() + READY_TIMEOUT_S
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise SystemExit(f"ugp serve exited with {process.returncode}")
        try:
            if httpx.get(f"{url}/readyz", timeout=2.0).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.2)
    raise SystemExit("the service did not become ready")


def post_pair(client: httpx.Client, pair: Pair) -> httpx.Response:
    files = {
        "source": ("source.bin", pair.source_bin, "application/octet-stream"),
        "target": ("target.bin", pair.target_bin, "application/octet-stream"),
    }
    return client.post("/register", files=files)


def peak_rss_mib(pid: int) -> float:
    """Peak resident set size of a process (VmHWM), MiB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmHWM in /proc status")


def run_client(
    index: int,
    url: str,
    pairs: list[Pair],
    references: list[np.ndarray],
    deadline: float,
    tolerance: float,
    outcome: Outcome,
) -> None:
    with httpx.Client(base_url=url, timeout=REQUEST_TIMEOUT_S) as client:
        turn = index
        while time.monotonic() < deadline:
            pair_index = turn % len(pairs)
            turn += 1
            start = time.perf_counter()
            response = post_pair(client, pairs[pair_index])
            seconds = time.perf_counter() - start
            with outcome.lock:
                if response.status_code == 200:
                    outcome.latencies_200.append(seconds)
                    transform = np.asarray(response.json()["transform"])
                    if not np.allclose(transform, references[pair_index], atol=tolerance):
                        outcome.mixed_up += 1
                    truth = pairs[pair_index].transform
                    rre = relative_rotation_error(transform[:3, :3], truth[:3, :3])
                    rte = relative_translation_error(transform[:3, 3], truth[:3, 3])
                    outcome.registered += int(is_registered(rre, rte))
                elif response.status_code == 503:
                    outcome.latencies_503.append(seconds)
                else:
                    outcome.other_statuses.append(response.status_code)
            if response.status_code == 503:
                wait = min(float(response.headers.get("Retry-After", 1)), MAX_RETRY_AFTER_S)
                time.sleep(max(0.0, min(wait, deadline - time.monotonic())))


def cache_counters(url: str) -> dict[str, float]:
    text = httpx.get(f"{url}/metrics", timeout=10.0).text
    wanted = (
        "ugp_encoding_cache_hits_total",
        "ugp_encoding_cache_misses_total",
        "ugp_overload_refusals_total",
    )
    counters: dict[str, float] = {}
    for line in text.splitlines():
        name = line.split("{")[0].split(" ")[0]
        if name in wanted:
            counters[name] = counters.get(name, 0.0) + float(line.rsplit(" ", 1)[1])
    return counters


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=16)
    parser.add_argument("--duration", type=float, default=30.0, help="seconds of load")
    parser.add_argument("--pairs", type=int, default=6)
    parser.add_argument(
        "--distance", type=float, default=10.0, help="metres between the scans of a pair"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-concurrent", type=int, default=1)
    parser.add_argument("--max-queued", type=int, default=2)
    parser.add_argument("--queue-wait", type=float, default=2.0)
    parser.add_argument("--cache-mb", type=float, default=0.0)
    parser.add_argument(
        "--tolerance", type=float, default=1e-3, help="max |T - reference| entry of a 200"
    )
    parser.add_argument("--model", type=Path, default=None)
    parser.add_argument("--json", type=Path, default=None, help="also write the report here")
    args = parser.parse_args()

    pairs = simulated_pairs(args.pairs, args.distance, args.seed)
    port = free_port()
    url = f"http://{LOOPBACK}:{port}"
    server = start_server(args, port)
    try:
        wait_ready(url, server)
        with httpx.Client(base_url=url, timeout=REQUEST_TIMEOUT_S) as client:
            references = []
            for pair in pairs:
                response = post_pair(client, pair)
                response.raise_for_status()
                references.append(np.asarray(response.json()["transform"]))
        outcome = Outcome()
        deadline = time.monotonic() + args.duration
        clients = [
            threading.Thread(
                target=run_client,
                args=(i, url, pairs, references, deadline, args.tolerance, outcome),
            )
            for i in range(args.clients)
        ]
        start = time.monotonic()
        for thread in clients:
            thread.start()
        for thread in clients:
            thread.join()
        elapsed = time.monotonic() - start
        report = {
            "clients": args.clients,
            "duration_s": round(elapsed, 1),
            "settings": {
                k: getattr(args, k)
                for k in (
                    "max_concurrent",
                    "max_queued",
                    "queue_wait",
                    "cache_mb",
                    "pairs",
                    "distance",
                )
            },
            "responses_200": len(outcome.latencies_200),
            "responses_503": len(outcome.latencies_503),
            "other_statuses": outcome.other_statuses,
            "mixed_up_200s": outcome.mixed_up,
            "registered_200s": outcome.registered,
            "throughput_per_s": round(len(outcome.latencies_200) / elapsed, 3),
            "latency_200_ms": _percentiles(outcome.latencies_200),
            "latency_503_ms": _percentiles(outcome.latencies_503),
            "server_peak_rss_mib": round(peak_rss_mib(server.pid), 1),
            "server_counters": cache_counters(url),
        }
    finally:
        server.terminate()
        server.wait(timeout=30)
    text = json.dumps(report, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")
    failed = bool(outcome.other_statuses) or outcome.mixed_up > 0 or not outcome.latencies_200
    return 1 if failed else 0


def _percentiles(seconds: list[float]) -> dict[str, float | None]:
    if not seconds:
        return {"p50": None, "p95": None}
    p50, p95 = np.percentile(np.asarray(seconds) * 1000.0, [50, 95])
    return {"p50": round(float(p50), 1), "p95": round(float(p95), 1)}


if __name__ == "__main__":
    sys.exit(main())
