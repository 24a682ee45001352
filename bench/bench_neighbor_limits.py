"""What fewer KPConv neighbours would save: the shipped weights exported with other per-stage
neighbour limits, against the bundled model, on the same clouds.

Run: .venv/bin/python -m bench.bench_neighbor_limits --limits 37 45 50 53 57 [--weights
     models/ugp_compact.pt] [--repeats 15] [--calibrate-percentile 60 --calibration-scans 48]

The weights do not depend on the limits (a KPConv sums over however many neighbours it gets), so
the export is the same network fed fewer neighbours, untrained for it. For each bundled sample
cloud the two encoders run alternately, one intra-op thread each, and the benchmark prints the
median single-thread CPU time of each (the calling thread's time.thread_time: other jobs on the
cores change it far less than the wall time) with the median of the paired ratios, and the cosine
of their superpoint and fine features (mean, min).
--calibrate-percentile P first prints calibrate_neighbor_limits(percentile=P) over the scans of
--calibration-scans / 2 pairs of the product's training stream (ugp_core.data.synthetic_pairs,
pair indices from 90000 on, cropped like the compact config), the rule the limits can come from.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from ugp_core.assets import bundled_model_path, sample_pair
from ugp_core.io import read_points
from ugp_core.pipeline.onnx_encoder import OnnxEncoder
from ugp_core.preprocess import crop_to_range, preprocess_cloud

CALIBRATION_PAIR_START = 90_000  # far beyond any run's iterations: pairs no run trains on soon


def calibrated_limits(percentile: float, num_scans: int, max_range: float | None) -> tuple:
    from ugp_core.data.synthetic_pairs import SyntheticPairs
    from ugp_core.geometry import calibrate_neighbor_limits
    from ugp_core.geometry.pyramid import PyramidConfig

    stream = SyntheticPairs()
    clouds = []
    for k in range(CALIBRATION_PAIR_START, CALIBRATION_PAIR_START + (num_scans + 1) // 2):
        pair = stream[k]
        clouds += [
            crop_to_range(np.asarray(c, np.float32), max_range) for c in (pair.source, pair.target)
        ]
    return calibrate_neighbor_limits(clouds, PyramidConfig(), percentile)


def export_with_limits(
    weights: Path, limits: tuple[int, ...], out: Path, bundled: OnnxEncoder
) -> None:
    """`weights` exported to `out` with `limits`, the bundled model's calibration and matching."""
    from export.checkpoint import load_checkpoint_model
    from export.export_model import confidence_path, export_model, read_confidence

    loaded = load_checkpoint_model(weights)
    model = loaded.model
    preprocess = model.config.preprocess
    pyramid = dataclasses.replace(preprocess.pyramid, neighbor_limits=limits)
    model.config = model.config.replace(preprocess=dataclasses.replace(preprocess, pyramid=pyramid))
    matching = bundled.metadata.config.matching
    export_model(
        model,
        out,
        training=loaded.training,
        confidence=read_confidence(confidence_path(bundled_model_path())),
        matching={"num_superpoint_correspondences": matching.num_superpoint_correspondences},
    )


def _cosines(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)
    return (a * b).sum(axis=1) / np.maximum(norms, 1e-12)


def compare(bundled: OnnxEncoder, variant: OnnxEncoder, repeats: int) -> None:
    pair = sample_pair()
    for name, path in (("source", pair.source), ("target", pair.target)):
        points = read_points(path)
        inputs = [
            preprocess_cloud(points, e.metadata.config.preprocess) for e in (bundled, variant)
        ]
        times: list[list[float]] = [[], []]
        outputs = []
        for _ in range(repeats):
            outputs = []
            for i, (encoder, cloud) in enumerate(zip((bundled, variant), inputs, strict=True)):
                start = time.thread_time()
                outputs.append(encoder.run(cloud))
                times[i].append(time.thread_time() - start)
        ratio = statistics.median(a / b for a, b in zip(*times, strict=True))
        superpoint = _cosines(outputs[0][0], outputs[1][0])
        fine = _cosines(outputs[0][1], outputs[1][1])
        print(
            f"{name}: CPU {1e3 * statistics.median(times[0]):.0f} ms bundled, "
            f"{1e3 * statistics.median(times[1]):.0f} ms with the limits; bundled / limits "
            f"{ratio:.2f}x (median of {repeats} paired runs); superpoint cosine mean "
            f"{superpoint.mean():.4f} min {superpoint.min():.3f}, fine mean {fine.mean():.4f} "
            f"min {fine.min():.3f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--limits", type=int, nargs="+", required=True, help="one per stage")
    parser.add_argument("--weights", type=Path, default=Path("models/ugp_compact.pt"))
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--calibrate-percentile", type=float, default=None)
    parser.add_argument("--calibration-scans", type=int, default=48)
    args = parser.parse_args()
    bundled = OnnxEncoder(bundled_model_path(), num_threads=1)
    print(f"bundled limits {bundled.metadata.config.preprocess.pyramid.neighbor_limits}")
    if args.calibrate_percentile is not None:
        limits = calibrated_limits(
            args.calibrate_percentile,
            args.calibration_scans,
            bundled.metadata.config.preprocess.max_range,
        )
        print(f"calibrate_neighbor_limits(percentile={args.calibrate_percentile:g}): {limits}")
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "limits.onnx"
        export_with_limits(args.weights, tuple(args.limits), out, bundled)
        print(f"limits {tuple(args.limits)}")
        compare(bundled, OnnxEncoder(out, num_threads=1), args.repeats)


if __name__ == "__main__":
    main()
