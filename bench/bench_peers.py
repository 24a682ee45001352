r"""UGP beside its peers on the same pairs in the same run: RR per distance split (+ mRR) and
median seconds per pair, with each peer's time as a multiple of ours.

    python -m bench.bench_peers --data data/sim/hdl64 --max-pairs 20
    python -m bench.bench_peers --data data/sim --sensor hdl32 --peers fpfh-100k kiss \
        --out bench_out/peers

Seconds per pair = encoding both clouds + matching, no cache (a cold pair), on this machine.
Needs the `bench` extra (open3d-cpu, kiss-matcher). Writes OUT/peers.md, OUT/peers.json and
OUT/pairs.jsonl (one record per method and pair) when --out is given.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from bench.peers import PEER_FACTORIES
from ugp_core.batch.registrar_spec import RegistrarSpec
from ugp_core.config import DEFAULT_ESTIMATOR
from ugp_core.evaluation.datasets import open_test_data, select_test_data
from ugp_core.evaluation.pose_check import evaluated_pairs
from ugp_core.evaluation.protocols import PAPER_DISTANCES, Condition
from ugp_core.evaluation.runner import evaluation_record
from ugp_core.evaluation.tables import build_table, distance_label, render_markdown

OURS = "UGP (ours)"


def register_timed(
    method: Any, source: np.ndarray, target: np.ndarray, estimator: str
) -> tuple[Any, float]:
    """(registration, seconds) for a cold pair: both encodings and the match."""
    start = time.perf_counter()
    registration = method.match(
        method.encode(source),
        method.encode(target),
        estimator=estimator,
        return_correspondences=True,
    )
    return registration, time.perf_counter() - start


def seconds_table(seconds: dict[str, list[float]]) -> str:
    ours = float(np.median(seconds[OURS]))
    lines = ["| Method | median s/pair | x ours |", "|---|---|---|"]
    for name, values in seconds.items():
        median = float(np.median(values))
        lines.append(f"| {name} | {median:.3f} | {median / ours:.2f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--data", required=True, help="test data (as ugp eval --data)")
    parser.add_argument(
        "--sensor", default=None, help="which sensor's data when --data holds several"
    )
    parser.add_argument("--sequences", nargs="+", default=None)
    parser.add_argument("--distances", type=float, nargs="+", default=list(PAPER_DISTANCES))
    parser.add_argument(
        "--max-pairs", type=int, default=20, help="pairs per distance split (evenly spaced)"
    )
    parser.add_argument(
        "--peers", nargs="+", default=list(PEER_FACTORIES), choices=list(PEER_FACTORIES)
    )
    parser.add_argument("--model", default=None, help="our ONNX model (default: the bundled one)")
    parser.add_argument("--registrar-factory", default=None, metavar="MODULE:CALLABLE")
    parser.add_argument("--out", default=None, help="folder for peers.md, peers.json, pairs.jsonl")
    args = parser.parse_args(argv)

    data = select_test_data(open_test_data(args.data, args.sequences), None, args.sensor)
    methods: dict[str, Any] = {
        OURS: RegistrarSpec(model_path=args.model, factory=args.registrar_factory).build()
    }
    for key in args.peers:
        peer = PEER_FACTORIES[key]()
        methods[peer.name] = peer
    estimators = {OURS: DEFAULT_ESTIMATOR}

    # The pairs `ugp eval` takes: on a drive with estimated poses, those whose ground truth
    # passes the ICP check, evenly spaced.
    jobs, dropped = evaluated_pairs(data.sequences, args.distances, args.max_pairs)
    records, seconds = [], {name: [] for name in methods}
    for distance, dataset, item in tqdm(jobs, desc="peers", unit="pair"):
        pair = dataset[item]
        pair_name = f"{pair.sequence}/{pair.source_index:06d}-{pair.target_index:06d}"
        for name, method in methods.items():
            registration, elapsed = register_timed(
                method, pair.source, pair.target, estimators.get(name, "ransac")
            )
            seconds[name].append(elapsed)
            record = evaluation_record(
                f"{name}@{distance_label(distance)}m/{pair_name}",
                Condition(name),
                distance,
                pair,
                registration,
            )
            record["run"]["seconds"] = elapsed
            records.append(record)

    title = (
        f"UGP and peers on {data.name} ({data.sensor}: {', '.join(s.name for s in data.sequences)})"
    )
    table = build_table(records, list(methods), args.distances, title)
    report = render_markdown(table) + "\n" + seconds_table(seconds)
    notes = [
        f"{count} pairs at {distance:g} m left out: their ground truth failed the ICP pose check"
        for distance, count in dropped.items()
        if count
    ]
    report += "".join(f"\n{note}\n" for note in notes)
    print(report, end="")
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "peers.md").write_text(report)
        medians = {name: float(np.median(values)) for name, values in seconds.items()}
        (out / "peers.json").write_text(
            json.dumps(table.to_dict() | {"median_seconds_per_pair": medians}, indent=2) + "\n"
        )
        with open(out / "pairs.jsonl", "w") as handle:
            for record in records:
                handle.write(json.dumps(record, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
