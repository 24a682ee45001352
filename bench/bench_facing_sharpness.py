"""Where the facing-sharpness gate sits: the loose answers' facing sharpness, right and wrong.

Run: .venv/bin/python -m bench.bench_facing_sharpness --data realdata/mulran-riverside02
     [--distances 10 20] [--max-pairs 20] [--threads 2]
     .venv/bin/python -m bench.bench_facing_sharpness --data synthetic [--num-pairs 60]

Each pair's answer is the default estimator's on all correspondences, refined (the fallback
chain's first candidate, before the corridor search: the answer the gate must judge when the
search cannot move it). The loose ones (alignment_sharpness < CORRIDOR_TRIGGER) have a facing
sharpness (ugp_core.pipeline.refine); per label (RRE < 5 deg and RTE < 2 m) the bench prints
their count, the range of their facing sharpness and how many fall below the gate
MIN_FACING_SHARPNESS. Pairs: on a drive, the ones `ugp eval` takes (ground truth passing the
ICP check, evenly spaced per distance); "synthetic", the calibration's validation stream (every
sensor, 5-40 m; export/calibration_samples.py). The range of every answer's alignment sharpness
is printed too (where CORRIDOR_TRIGGER sits).
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator

import numpy as np
from tqdm import tqdm

from export.calibration_samples import synthetic_stream
from ugp_core.evaluation.datasets import open_test_data, select_test_data
from ugp_core.evaluation.pose_check import evaluated_pairs
from ugp_core.metrics import is_registered, registration_errors
from ugp_core.pipeline import Registrar
from ugp_core.pipeline.confidence import MIN_FACING_SHARPNESS


def _drive_pairs(args: argparse.Namespace) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    data = select_test_data(open_test_data(args.data), None, args.sensor)
    for _, dataset, item in evaluated_pairs(data.sequences, args.distances, args.max_pairs)[0]:
        pair = dataset[item]
        yield pair.source, pair.target, pair.transform


def _synthetic_pairs(num_pairs: int) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    stream = synthetic_stream("val")
    for k in range(num_pairs):
        pair = stream[k]
        yield pair.source, pair.target, pair.transform


def _span(values: list[float]) -> str:
    return f"{min(values):.3f} .. {max(values):.3f}" if values else "-"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--data", required=True, help="test data (as ugp eval --data) or synthetic")
    parser.add_argument("--sensor", default=None)
    parser.add_argument("--distances", type=float, nargs="+", default=[10.0, 20.0])
    parser.add_argument("--max-pairs", type=int, default=20, help="per distance, on a drive")
    parser.add_argument("--num-pairs", type=int, default=60, help="synthetic pairs")
    parser.add_argument("--threads", type=int, default=2, help="onnxruntime intra-op threads")
    args = parser.parse_args(argv)

    registrar = Registrar(num_threads=args.threads)
    pairs = _synthetic_pairs(args.num_pairs) if args.data == "synthetic" else _drive_pairs(args)
    facing: dict[str, list[float]] = {"right": [], "wrong": []}
    sharpness: dict[str, list[float]] = {"right": [], "wrong": []}
    for source_points, target_points, truth in tqdm(pairs, desc="pairs", unit="pair"):
        source, target = registrar.encode(source_points), registrar.encode(target_points)
        answer, _ = registrar.match_with_features(source, target)[0]
        label = "right" if is_registered(*registration_errors(answer.transform, truth)) else "wrong"
        sharpness[label].append(answer.alignment_sharpness)
        if answer.facing_sharpness is not None:
            facing[label].append(answer.facing_sharpness)
    print(
        "| answer | pairs | alignment sharpness | loose | facing sharpness of the loose | "
        f"below the gate {MIN_FACING_SHARPNESS:g} |\n| --- | --- | --- | --- | --- | --- |"
    )
    for label, values in facing.items():
        below = sum(v < MIN_FACING_SHARPNESS for v in values)
        print(
            f"| {label} | {len(sharpness[label])} | {_span(sharpness[label])} | {len(values)} | "
            f"{_span(values)} | {below} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
