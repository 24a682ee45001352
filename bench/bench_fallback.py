"""The fallback chain's effect on accuracy, on `ok`, and its worst-case time (bundled model).

Run: .venv/bin/python -m bench.bench_fallback [--pairs 20] [--negatives 10] [--threads 1]
     [--budget-ms 1500] [--distances 10 20 30 40] [--first-pair 0] [--out bench_fallback.json]

Pairs are simulated on the fly at the --distances in turn, every sensor's real table (the
training ones and the held-out hdl32) and the validation styles in turn, from world seeds
BENCH_WORLD_SEEDS + k (5e7 + k, k from --first-pair): disjoint from training (1e7 + k), the
training validation set (2e7 + k) and the confidence calibration's splits (3e7 + k, 4e7 + k).
Negatives pair the source of pair k with the target of pair k + 1 (two different worlds: no
overlap, never correct).

Both clouds are encoded once; the same encodings are then matched with the chain off (the
requested estimator alone, RANSAC) and on, so the two rows differ only by the chain. Reports,
for each: RR (RRE < 5 deg and RTE < 2 m) per distance and overall, ok-precision (share of ok
answers that are correct), ok-recall (share of correct answers flagged ok), wrong answers and
negatives flagged ok, and match time (median, max: the worst case of the chain).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

BENCH_WORLD_SEEDS = 50_000_000
DISTANCES = (10.0, 20.0, 30.0, 40.0)


def simulated_pairs(count: int, first: int, distances: tuple[float, ...]) -> list[Any]:
    """`count` RegistrationPairs: distances, sensors and styles in turn (see module docstring)."""
    from ugp_core.data.sensors import get_sensor
    from ugp_core.data.synthetic_pairs import (
        HELD_OUT_SENSORS,
        TRAIN_SENSORS,
        VALIDATION_STYLES,
        simulate_pair,
    )

    sensors = TRAIN_SENSORS + HELD_OUT_SENSORS
    pairs = []
    for k in range(first, first + count):
        distance = distances[k % len(distances)]
        sensor = sensors[k % len(sensors)]
        style = VALIDATION_STYLES[k % len(VALIDATION_STYLES)]
        rng = np.random.default_rng([BENCH_WORLD_SEEDS, k])
        pairs.append(
            simulate_pair(
                style,
                get_sensor(sensor),
                BENCH_WORLD_SEEDS + k,
                distance,
                rng,
                f"bench-{k}-{sensor}-{style}-{distance:g}m",
            )
        )
    return pairs


def outcome(registration: Any, truth: np.ndarray | None, match_ms: float) -> dict[str, Any]:
    """One answer's record; truth None for a negative (no overlap: never correct)."""
    from ugp_core.metrics import is_registered, registration_errors

    correct = False
    if truth is not None:
        rre, rte = registration_errors(registration.transform, truth)
        correct = bool(is_registered(rre, rte))
    return {
        "correct": correct,
        "ok": bool(registration.ok),
        "confidence": float(registration.confidence),
        "estimator": registration.estimator,
        "attempts": [attempt.to_dict() for attempt in registration.attempts],
        "match_ms": match_ms,
    }


def summary(
    records: list[dict[str, Any]], negatives: list[dict[str, Any]], distances: tuple[float, ...]
) -> dict[str, Any]:
    correct = [r for r in records if r["correct"]]
    flagged = [r for r in records if r["ok"]]
    times = [r["match_ms"] for r in records + negatives]
    return {
        "rr_by_distance": {
            f"{d:g}": float(np.mean([r["correct"] for r in records if r["distance"] == d]))
            for d in distances
            if any(r["distance"] == d for r in records)
        },
        "rr": float(np.mean([r["correct"] for r in records])),
        "ok_precision": sum(r["correct"] for r in flagged) / len(flagged) if flagged else None,
        "ok_recall": sum(r["ok"] for r in correct) / len(correct) if correct else None,
        "wrong_flagged_ok": sum(r["ok"] and not r["correct"] for r in records),
        "wrong": sum(not r["correct"] for r in records),
        "negatives_flagged_ok": sum(r["ok"] for r in negatives),
        "chains_past_first": sum(len(r["attempts"]) > 1 for r in records + negatives),
        "answered_by": {
            e: sum(r["estimator"] == e for r in records + negatives)
            for e in sorted({r["estimator"] for r in records + negatives})
        },
        "match_ms_median": statistics.median(times),
        "match_ms_max": max(times),
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    from ugp_core.pipeline import Registrar
    from ugp_core.pipeline.fallback import FallbackConfig

    registrar = Registrar(
        num_threads=args.threads, fallback=FallbackConfig(budget_ms=args.budget_ms)
    )
    start = time.perf_counter()
    distances = tuple(args.distances)
    pairs = simulated_pairs(args.pairs, args.first_pair, distances)
    print(f"simulated {len(pairs)} pairs in {time.perf_counter() - start:.0f} s")
    encodings = [(registrar.encode(p.source), registrar.encode(p.target)) for p in pairs]
    jobs: list[tuple[tuple[Any, Any], np.ndarray | None, float | None, str]]
    rows: dict[str, dict[str, list[dict[str, Any]]]] = {
        name: {"pairs": [], "negatives": []} for name in ("chain off", "chain on")
    }
    jobs = [
        (e, p.transform, distances[(args.first_pair + k) % len(distances)], "pairs")
        for k, (e, p) in enumerate(zip(encodings, pairs, strict=True))
    ]
    for k in range(min(args.negatives, len(pairs) - 1)):
        jobs.append(((encodings[k][0], encodings[k + 1][1]), None, None, "negatives"))
    for (source, target), truth, distance, kind in jobs:
        for name, fallback in (("chain off", False), ("chain on", True)):
            match_start = time.perf_counter()
            registration = registrar.match(source, target, fallback=fallback)
            record = outcome(registration, truth, 1e3 * (time.perf_counter() - match_start))
            record["distance"] = distance
            rows[name][kind].append(record)
    return {
        "load_average": os.getloadavg(),
        "budget_ms": args.budget_ms,
        "threads": args.threads,
        "world_seeds": f"{BENCH_WORLD_SEEDS} + k",
        **{name: summary(row["pairs"], row["negatives"], distances) for name, row in rows.items()},
        "records": rows,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=20)
    parser.add_argument("--negatives", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--budget-ms", type=float, default=1500.0)
    parser.add_argument("--distances", type=float, nargs="+", default=list(DISTANCES))
    parser.add_argument("--first-pair", type=int, default=0, help="k of the first world seed")
    parser.add_argument("--out", type=Path, default=None, help="also write everything as JSON")
    args = parser.parse_args()
    result = run(args)
    for name in ("chain off", "chain on"):
        print(name, json.dumps(result[name]))
    print(f"load average {result['load_average']}")
    if args.out is not None:
        args.out.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
