"""The corridor search's effect and cost: the same encodings matched with it on and off.

Run: .venv/bin/python -m bench.bench_corridor --data realdata/mulran-riverside02
     [--distances 10 20] [--max-pairs 12] [--threads 2] [--rounds 2]

Pairs are the ones `ugp eval` takes (on a drive with estimated poses, those whose ground truth
passes the ICP check), evenly spaced. Each pair is encoded once; its encodings are then matched
(Registrar.match, the default estimator and fallback chain) with the search off
(the registrar's CORRIDOR_TRIGGER below any sharpness) and on, alternating for --rounds
rounds so that the machine's drift hits both alike. Reports, per distance and setting: RR
(RRE < 5 deg and RTE < 2 m), ok answers correct / wrong, answers the search moved, and the
match time (timings_ms match + estimate + refine; median and max, the worst case) over the pairs
where the search ran. The load average is printed: other jobs slow every figure down.
"""

from __future__ import annotations

import argparse
import os
import statistics
from collections import defaultdict
from typing import Any

import numpy as np
from tqdm import tqdm

import ugp_core.pipeline.registrar as registrar_module
from ugp_core.evaluation.datasets import open_test_data, select_test_data
from ugp_core.evaluation.pose_check import evaluated_pairs
from ugp_core.metrics import is_registered, registration_errors
from ugp_core.pipeline import Registrar

SETTINGS = {"search off": -np.inf, "search on": registrar_module.CORRIDOR_TRIGGER}


def _match(registrar: Registrar, source, target, trigger: float) -> Any:
    registrar_module.CORRIDOR_TRIGGER = trigger
    try:
        return registrar.match(source, target)
    finally:
        registrar_module.CORRIDOR_TRIGGER = SETTINGS["search on"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--data", required=True, help="test data (as ugp eval --data)")
    parser.add_argument("--sensor", default=None)
    parser.add_argument("--distances", type=float, nargs="+", default=[10.0, 20.0])
    parser.add_argument("--max-pairs", type=int, default=12)
    parser.add_argument("--threads", type=int, default=2, help="onnxruntime intra-op threads")
    parser.add_argument("--rounds", type=int, default=2, help="matches per pair and setting")
    args = parser.parse_args(argv)

    data = select_test_data(open_test_data(args.data), None, args.sensor)
    registrar = Registrar(num_threads=args.threads)
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    rows: dict[tuple[float, str], dict[str, Any]] = defaultdict(
        lambda: {"pairs": 0, "registered": 0, "ok_right": 0, "ok_wrong": 0, "moved": 0}
    )
    searched_ms: dict[str, list[float]] = {name: [] for name in SETTINGS}
    jobs, _ = evaluated_pairs(data.sequences, args.distances, args.max_pairs)
    for distance, dataset, item in tqdm(jobs, desc="pairs", unit="pair"):
        pair = dataset[item]
        source, target = registrar.encode(pair.source), registrar.encode(pair.target)
        answers: dict[str, Any] = {}
        times: dict[str, list[float]] = {name: [] for name in SETTINGS}
        for _ in range(args.rounds):
            for name, trigger in SETTINGS.items():
                answers[name] = _match(registrar, source, target, trigger)
                stages = answers[name].timings_ms
                times[name].append(sum(stages[s] for s in ("match", "estimate", "refine")))
        # The search ran where the answer without it was loose along its weakest direction.
        searched = answers["search off"].alignment_sharpness < SETTINGS["search on"]
        for name, answer in answers.items():
            row = rows[(distance, name)]
            right = bool(is_registered(*registration_errors(answer.transform, pair.transform)))
            row["pairs"] += 1
            row["registered"] += right
            row["ok_right"] += answer.ok and right
            row["ok_wrong"] += answer.ok and not right
            row["moved"] += answer.corridor_shift != 0.0
            if searched:
                searched_ms[name].append(statistics.median(times[name]))
    print(
        "| distance | setting | RR | ok and right | ok and wrong | moved |\n"
        "| --- | --- | --- | --- | --- | --- |"
    )
    for (distance, name), row in sorted(rows.items()):
        print(
            f"| {distance:g} m | {name} | {row['registered']} / {row['pairs']} | "
            f"{row['ok_right']} | {row['ok_wrong']} | {row['moved']} |"
        )
    for name, values in searched_ms.items():
        if values:
            print(
                f"{name}: match + estimate + refine over the {len(values)} searched pairs: "
                f"median {statistics.median(values):.0f} ms, max {max(values):.0f} ms"
            )
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
