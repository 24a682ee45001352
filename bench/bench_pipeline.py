"""End-to-end speed and memory of the onnxruntime pipeline on 2 CPU cores.

Run: .venv/bin/python -m bench.bench_pipeline [--model PATH] [--baseline-model PATH] [--data ROOT]
     [--threads 2] [--repeats 9]

Pair: the first 10 m pair of the validation split of a simulated 64-beam dataset (KITTI .bin,
~120k points per scan; default data/sim/hdl64), else one simulated on the fly. Model: --model,
else the bundled ugp_core/assets/ugp_compact.onnx, else an untrained compact export (speed does not
depend on the weights). Measures, in this order:
  1. end-to-end Registrar.register(source.bin, target.bin): median of each stage (read,
     preprocess, encode summed over both clouds, which register() reads and preprocesses on two
     threads at once and encodes as the encoder admits runs, match, estimate) and of the total;
     and, as the baseline in the same process, the same work one cloud after the other (read,
     encode, read, encode, match)
  2. match() on two cached encodings (matched before: the target's KD-tree is built), and its
     match / estimate / refine split
  3. peak RSS of the process so far (resource.getrusage): the pipeline alone, torch not imported
  4. onnxruntime vs torch encode time on the same preprocessed cloud, same thread count (this
     imports torch; the torch model is an untrained one of the ONNX model's config)
  5. with --baseline-model (e.g. an earlier export,
     `git show REV:ugp_core/assets/ugp_compact.onnx`):
     end-to-end register() of both models, alternating run by run so that the machine's drift
     hits both alike, and the median of the paired ratios (numpy code is the same for both, so
     this compares the encoder graphs)
Model export and pair simulation run in child processes so they do not count towards the RSS.
The machine load average is printed: other jobs on the 2 cores slow every figure down.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TARGET_END_TO_END_MS = 1000.0
TARGET_CACHED_MATCH_MS = 50.0  # issue 17; bench/bench_match.py compares with a baseline
TARGET_ESTIMATE_REFINE_MS = 80.0  # issue 16: estimation + refinement + verification
TARGET_PEAK_RSS_MB = 1536.0
PAIR_DISTANCE_M = 10.0
DEFAULT_DATA = Path("data/sim/hdl64")
STAGES = ("read", "preprocess", "encode", "match", "estimate", "refine", "total")


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def _dataset_pair(root: Path) -> tuple[Path, Path] | None:
    """Scan files of the first PAIR_DISTANCE_M pair of the root's validation split (None when the
    root has none, e.g. a dataset built with --splits test: never benchmark on test worlds)."""
    from ugp_core.data import make_pair_indices, split_sequences

    if not (root / "splits.json").exists():
        return None
    try:
        sequences = split_sequences(root, "val")
    except KeyError:
        return None
    for sequence in sequences:
        pairs = make_pair_indices(sequence.lidar_poses(), PAIR_DISTANCE_M)
        if pairs:
            scans = sorted((sequence.directory / "velodyne").glob("*.bin"))
            return scans[pairs[0][0]], scans[pairs[0][1]]
    return None


_SIMULATE = """
import sys
from ugp_core.data import make_pair_indices
from ugp_core.data.sequence import SimulatedDrive, SimulationSpec
drive = SimulatedDrive(SimulationSpec(style="urban", sensor="hdl64", num_frames=30, seed=5))
i, j = make_pair_indices(drive.poses, {distance})[0]
drive.scan(i).xyzi().tofile(sys.argv[1]); drive.scan(j).xyzi().tofile(sys.argv[2])
"""


def _simulated_pair(directory: Path) -> tuple[Path, Path]:
    paths = directory / "source.bin", directory / "target.bin"
    script = _SIMULATE.format(distance=PAIR_DISTANCE_M)
    subprocess.run([sys.executable, "-c", script, *map(str, paths)], check=True)
    return paths


def _model_path(requested: str | None, directory: Path) -> tuple[Path, str]:
    from ugp_core.pipeline import DEFAULT_MODEL_PATH

    if requested:
        return Path(requested), "given"
    if DEFAULT_MODEL_PATH.exists():
        return DEFAULT_MODEL_PATH, "bundled"
    path = directory / "ugp_random_compact.onnx"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "ugp_core.cli",
            "export",
            "--random-init",
            "compact",
            "--out",
            str(path),
        ],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    return path, "untrained compact (random init, seed 0)"


def _median_ms(function, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(1e3 * (time.perf_counter() - start))
    return statistics.median(times)


def _torch_vs_onnx(
    registrar, points: np.ndarray, threads: int, repeats: int
) -> tuple[float, float]:
    """Median encode ms (onnxruntime, torch) of one preprocessed cloud, same thread count."""
    import torch

    from ugp_core.model import UGP, CloudEncoder, encoder_arrays
    from ugp_core.pipeline.onnx_encoder import OnnxEncoder
    from ugp_core.preprocess import preprocess_cloud

    torch.set_num_threads(threads)
    inputs = preprocess_cloud(points, registrar.config.preprocess)
    session = OnnxEncoder(registrar.model_path, threads)
    session.run(inputs)  # warm-up
    onnx_ms = _median_ms(lambda: session.run(inputs), repeats)
    torch.manual_seed(0)
    encoder = CloudEncoder(UGP(registrar.config).eval())
    tensors = [torch.from_numpy(a) for a in encoder_arrays(inputs)]
    with torch.no_grad():
        encoder(*tensors)  # warm-up (allocator, oneDNN primitives), as the session had one
        torch_ms = _median_ms(lambda: encoder(*tensors), repeats)
    return onnx_ms, torch_ms


def _paired_end_to_end(registrar, baseline, pair, repeats: int) -> tuple[float, float, float]:
    """Alternating register() runs of two registrars on the same pair: (median ms of each, median
    of the per-round ratios baseline / registrar)."""
    baseline.register(*pair)  # warm-up, as the model had one
    rounds = [
        (
            registrar.register(*pair).timings_ms["total"],
            baseline.register(*pair).timings_ms["total"],
        )
        for _ in range(repeats)
    ]
    model_ms, baseline_ms = (statistics.median(column) for column in zip(*rounds, strict=True))
    return model_ms, baseline_ms, statistics.median(b / m for m, b in rounds)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--model", help="ONNX model (default: bundled, else an untrained compact export)"
    )
    parser.add_argument(
        "--data",
        default=str(DEFAULT_DATA),
        help="KITTI-layout root with splits.json (default data/sim/hdl64)",
    )
    parser.add_argument(
        "--threads",
        type=int,
        default=2,
        help="onnxruntime (and torch) intra-op threads (default 2)",
    )
    parser.add_argument(
        "--repeats", type=int, default=9, help="runs per measurement (median reported)"
    )
    parser.add_argument(
        "--baseline-model",
        help="ONNX model to compare end to end with, run for run (see docstring)",
    )
    args = parser.parse_args(argv)

    from ugp_core.io import read_points
    from ugp_core.pipeline import Registrar

    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        pair = _dataset_pair(Path(args.data)) or _simulated_pair(scratch)
        model_path, model_kind = _model_path(args.model, scratch)
        registrar = Registrar(model_path, num_threads=args.threads)
        points = [read_points(p) for p in pair]
        print(
            f"model: {model_path} ({model_kind}, {registrar.model_name} {registrar.model_version})"
        )
        print(f"pair: {pair[0]} ({len(points[0])} points) -> {pair[1]} ({len(points[1])} points)")
        print(
            f"threads: {args.threads}, repeats: {args.repeats}, load average before: "
            f"{os.getloadavg()[0]:.2f}"
        )

        registrar.register(*pair)  # warm-up: onnxruntime allocations, page cache
        runs = [registrar.register(*pair).timings_ms for _ in range(args.repeats)]
        medians = {stage: statistics.median(r[stage] for r in runs) for stage in STAGES}

        def one_after_the_other() -> None:
            registrar.match(*(registrar.encode(read_points(p)) for p in pair))

        sequential_ms = _median_ms(one_after_the_other, args.repeats)
        encodings = [registrar.encode(p) for p in points]
        cached = [registrar.match(*encodings).timings_ms for _ in range(max(args.repeats, 10) + 1)]
        cached_split = {
            stage: statistics.median(t[stage] for t in cached[1:])
            for stage in ("match", "estimate", "refine")
        }
        cached_match_ms = _median_ms(lambda: registrar.match(*encodings), max(args.repeats, 10))
        pipeline_rss_mb = _peak_rss_mb()
        onnx_ms, torch_ms = _torch_vs_onnx(registrar, points[0], args.threads, args.repeats)
        paired = None
        if args.baseline_model:
            baseline = Registrar(args.baseline_model, num_threads=args.threads)
            paired = _paired_end_to_end(registrar, baseline, pair, args.repeats)

    print("\nend-to-end register(source.bin, target.bin), median ms per stage:")
    for stage in STAGES:
        note = (
            " (sum over both clouds, prepared concurrently)"
            if stage in ("read", "preprocess", "encode")
            else ""
        )
        print(f"  {stage:<10} {medians[stage]:8.1f}{note}")
    verdict = lambda value, target: "ok" if value <= target else "OVER TARGET"  # noqa: E731
    print(
        f"  -> end-to-end {medians['total']:.0f} ms (target <= {TARGET_END_TO_END_MS:.0f}): "
        f"{verdict(medians['total'], TARGET_END_TO_END_MS)}"
    )
    print(
        f"  baseline, one cloud after the other: {sequential_ms:.0f} ms "
        f"-> concurrent clouds are {sequential_ms / medians['total']:.2f}x faster"
    )
    print(
        f"cached match (two stored encodings): {cached_match_ms:.1f} ms (target <= "
        f"{TARGET_CACHED_MATCH_MS:.0f}): {verdict(cached_match_ms, TARGET_CACHED_MATCH_MS)}"
    )
    estimate_refine = cached_split["estimate"] + cached_split["refine"]
    print(
        f"  of which match {cached_split['match']:.1f}, estimate {cached_split['estimate']:.1f}, "
        f"refine {cached_split['refine']:.1f} ms; estimate + refine {estimate_refine:.1f} ms "
        f"(target <= {TARGET_ESTIMATE_REFINE_MS:.0f}): "
        f"{verdict(estimate_refine, TARGET_ESTIMATE_REFINE_MS)}"
    )
    print(
        f"peak RSS, pipeline only: {pipeline_rss_mb:.0f} MB (target <= {TARGET_PEAK_RSS_MB:.0f}): "
        f"{verdict(pipeline_rss_mb, TARGET_PEAK_RSS_MB)}; after the torch comparison: "
        f"{_peak_rss_mb():.0f} MB"
    )
    print(
        f"encode one cloud: onnxruntime {onnx_ms:.0f} ms, torch {torch_ms:.0f} ms "
        f"-> torch/onnxruntime = {torch_ms / onnx_ms:.2f}x"
    )
    if paired is not None:
        model_ms, baseline_ms, ratio = paired
        print(
            f"against --baseline-model {args.baseline_model}, run for run: end-to-end "
            f"{model_ms:.0f} ms vs {baseline_ms:.0f} ms (medians) -> baseline/model = "
            f"{ratio:.2f}x (median of paired ratios)"
        )
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
