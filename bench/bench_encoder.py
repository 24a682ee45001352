"""Encoder speed on the CPU: session options, pair layouts and int8 variants, as ratios against the
fp32 model as OnnxEncoder loads it, all measured in one run on the same clouds.

Run: .venv/bin/python -m bench.bench_encoder [--model PATH] [--repeats 7] [--calibration-scans 2]
     [--baseline-model PATH] [--no-int8] [--sensitivity]

Clouds: the bundled sample pair (ugp_core/assets/sample, two OS1-64 scans in no dataset split).
Measures, in this order:
  1. session creation: the file as OnnxEncoder opens it (a saved optimised graph, no passes) and
     the same file with onnxruntime's "all" passes run again at every start
  2. one-cloud encode of both sample clouds, variants alternated run by run so that the load of a
     shared machine hits them alike: median wall and process CPU ms, and fp32 / variant ratios.
     Variants: fp32 with OnnxEncoder's options at --threads (the baseline); fp32 with the "all"
     level (layout transforms for this CPU); fp32 with 1 intra-op thread; fp32 in onnxruntime's
     parallel execution mode (2 inter-op threads of 1 intra-op thread); --baseline-model (e.g.
     `git show REV:ugp_core/assets/ugp_compact.onnx`) as OnnxEncoder serves it, on the clouds
     preprocessed with its own settings (its neighbour limits may differ); unless --no-int8,
     the int8 variants of bench/int8_variants.py ("all" level, so that onnxruntime fuses the
     quantised nodes into its int8 kernels), calibrated on --calibration-scans simulated scans of
     each of its sensors
  3. pair layouts (the two sample clouds, what register() does): one after the other with
     --threads threads (register()'s default) against both at once with one thread each (what
     `--num-threads 1` gives: register() then admits two runs at a time)
  4. agreement with fp32: superpoint feature cosine of each variant on both clouds (mean, min)
  5. with --sensitivity: superpoint cosine of dynamic int8 on one weight-node group at a time
Speed figures are ratios within this run: other jobs on the cores slow every figure down (the
load average is printed). Accuracy gates for a variant are separate (registration of test pairs).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort

from bench import int8_variants
from ugp_core.assets import bundled_model_path
from ugp_core.pipeline.onnx_encoder import OnnxEncoder
from ugp_core.preprocess import named_encoder_arrays, preprocess_cloud

SAMPLE = Path(__file__).resolve().parents[1] / "ugp_core" / "assets" / "sample"
Feed = dict[str, np.ndarray]


def _session(
    path: Path, level: ort.GraphOptimizationLevel, threads: int, inter_op: int = 1
) -> ort.InferenceSession:
    """A session with OnnxEncoder's options (no spinning, no arena); inter_op > 1: the parallel
    execution mode, which runs independent branches (point and BEV encoders) at once."""
    options = ort.SessionOptions()
    options.graph_optimization_level = level
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = inter_op
    if inter_op > 1:
        options.execution_mode = ort.ExecutionMode.ORT_PARALLEL
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    options.enable_cpu_mem_arena = False
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def _feeds(encoder: OnnxEncoder, clouds: list[np.ndarray]) -> list[Feed]:
    config = encoder.metadata.config.preprocess
    feeds = []
    for cloud in clouds:
        named = named_encoder_arrays(preprocess_cloud(cloud, config))
        feeds.append({name: named[name] for name in encoder.metadata.input_names})
    return feeds


def _cosines(features: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(M,) cosine of matching rows of two (M, d) feature arrays."""
    dots = np.sum(features * reference, axis=1)
    return dots / (np.linalg.norm(features, axis=1) * np.linalg.norm(reference, axis=1))


def _encode_each(session: ort.InferenceSession, feeds: list[Feed]) -> Callable[[], object]:
    """A call that runs `session` on every feed, one after the other."""
    return lambda: [session.run(None, feed) for feed in feeds]


def _alternated(
    functions: Mapping[str, Callable[[], object]], repeats: int
) -> dict[str, tuple[float, float]]:
    """{name: (median wall s, median process CPU s)} over `repeats` rounds, one call of every
    function a round in alternating order (after one warm-up call each)."""
    for function in functions.values():
        function()
    wall: dict[str, list[float]] = {name: [] for name in functions}
    cpu: dict[str, list[float]] = {name: [] for name in functions}
    for round_ in range(repeats):
        # Every other round backwards: the first call of a round measured up to 1.15x slower
        # than the same session later in it (two identical 1-thread sessions in one run).
        order = list(functions.items())
        for name, function in order[::-1] if round_ % 2 else order:
            start, start_cpu = time.perf_counter(), time.process_time()
            function()
            wall[name].append(time.perf_counter() - start)
            cpu[name].append(time.process_time() - start_cpu)
    return {name: (statistics.median(wall[name]), statistics.median(cpu[name])) for name in wall}


def _print_ratios(title: str, medians: dict[str, tuple[float, float]], baseline: str) -> None:
    base_wall, base_cpu = medians[baseline]
    print(f"\n{title} (ratio = {baseline} / variant: > 1 is faster)")
    for name, (wall, cpu) in medians.items():
        print(
            f"  {name:34s} wall {1e3 * wall:7.0f} ms  x{base_wall / wall:5.2f}   "
            f"CPU {1e3 * cpu:7.0f} ms  x{base_cpu / cpu:5.2f}"
        )


def _int8_models(model: Path, encoder: OnnxEncoder, scratch: Path, scans: int) -> dict[str, Path]:
    proto = onnx.load(str(model))
    nodes = int8_variants.mixed_nodes(proto)
    start = time.perf_counter()
    clouds = int8_variants.calibration_clouds(scans)
    calibration = _feeds(encoder, clouds)
    print(
        f"\nint8: {len(nodes)} of {len(int8_variants.weight_nodes(proto))} weight nodes "
        f"quantised; {len(clouds)} calibration scans simulated and preprocessed in "
        f"{time.perf_counter() - start:.0f} s"
    )
    return {
        "int8 dynamic": int8_variants.quantize_dynamic_variant(
            model, scratch / "dynamic.onnx", nodes
        ),
        "int8 qdq": int8_variants.quantize_qdq_variant(
            model, scratch / "qdq.onnx", nodes, calibration
        ),
    }


def _sensitivity(model: Path, feed: Feed, reference: np.ndarray, scratch: Path) -> None:
    proto = onnx.load(str(model))
    names = int8_variants.weight_nodes(proto)
    groups = int8_variants.node_groups(names) | {"every weight node": names}
    print("\nsensitivity: dynamic int8 on one group at a time, first sample cloud")
    for group, nodes in groups.items():
        path = int8_variants.quantize_dynamic_variant(model, scratch / "group.onnx", nodes)
        session = _session(path, ort.GraphOptimizationLevel.ORT_ENABLE_ALL, 2)
        features = session.run(None, feed)[0]
        cosine = _cosines(features, reference)
        print(f"  {group:28s} {len(nodes):3d} nodes  cosine mean {cosine.mean():.4f}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=bundled_model_path())
    parser.add_argument("--threads", type=int, default=2, help="intra-op threads of the baseline")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--calibration-scans", type=int, default=2, help="per sensor")
    parser.add_argument(
        "--baseline-model", type=Path, help="another export, served as OnnxEncoder serves it"
    )
    parser.add_argument("--no-int8", action="store_true")
    parser.add_argument("--sensitivity", action="store_true")
    args = parser.parse_args(argv)
    print(f"model {args.model}, onnxruntime {ort.__version__}, load {os.getloadavg()}")

    encoder = OnnxEncoder(args.model, args.threads)
    clouds = [
        np.fromfile(SAMPLE / f"{name}.bin", np.float32).reshape(-1, 4)[:, :3]
        for name in ("source", "target")
    ]
    feeds = _feeds(encoder, clouds)
    level_all = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    starts = _alternated(
        {
            "as loaded (saved graph, no passes)": lambda: OnnxEncoder(args.model, args.threads),
            "passes at every start ('all')": lambda: OnnxEncoder(args.model, args.threads, "all"),
        },
        3,
    )
    _print_ratios("session creation", starts, "as loaded (saved graph, no passes)")

    with tempfile.TemporaryDirectory() as scratch_dir:
        scratch = Path(scratch_dir)
        sessions = {
            "fp32": encoder.session,
            "fp32 'all' level": _session(args.model, level_all, args.threads),
            "fp32 1 thread": OnnxEncoder(args.model, 1).session,
            "fp32 parallel mode, 2 x 1 thread": _session(
                args.model, ort.GraphOptimizationLevel.ORT_DISABLE_ALL, 1, inter_op=2
            ),
        }
        # Every session runs on the inputs of the model it was given; only a baseline model may
        # preprocess differently (other neighbour limits: other input shapes).
        inputs = {name: feeds for name in sessions}
        if args.baseline_model is not None:
            baseline = OnnxEncoder(args.baseline_model, args.threads)
            sessions["--baseline-model"] = baseline.session
            inputs["--baseline-model"] = _feeds(baseline, clouds)
        if not args.no_int8:
            for name, path in _int8_models(
                args.model, encoder, scratch, args.calibration_scans
            ).items():
                sessions[name] = _session(path, level_all, args.threads)
                inputs[name] = feeds
        single = {name: _encode_each(session, inputs[name]) for name, session in sessions.items()}
        _print_ratios(
            f"encode of the 2 sample clouds, one after the other, {args.threads} threads unless "
            "named",
            _alternated(single, args.repeats),
            "fp32",
        )

        one_thread = OnnxEncoder(args.model, 1).session

        def side_by_side() -> None:
            other = threading.Thread(target=one_thread.run, args=(None, feeds[1]))
            other.start()
            one_thread.run(None, feeds[0])
            other.join()

        layouts: dict[str, Callable[[], object]] = {
            f"one after the other, {args.threads} threads": single["fp32"],
            "side by side, 1 thread each": side_by_side,
        }
        _print_ratios(
            "pair layouts, fp32",
            _alternated(layouts, args.repeats),
            f"one after the other, {args.threads} threads",
        )

        references = [encoder.session.run(None, feed)[0] for feed in feeds]
        print("\nsuperpoint feature cosine against fp32, both sample clouds")
        for name, session in sessions.items():
            pairs = zip(inputs[name], references, strict=True)
            cosine = np.concatenate([_cosines(session.run(None, f)[0], r) for f, r in pairs])
            print(f"  {name:34s} mean {cosine.mean():.5f}  min {cosine.min():.5f}")
        if args.sensitivity:
            _sensitivity(args.model, feeds[0], references[0], scratch)
    print(f"\nload at the end {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
