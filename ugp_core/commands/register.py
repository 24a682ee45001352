"""`ugp register SOURCE TARGET`: register two scan files with the ONNX pipeline (no torch).

--json prints exactly the result object of Registration.to_dict(): transform, ok, confidence,
inliers, num_correspondences, estimator, attempts, refined, fitness, translation_conditioning,
alignment_sharpness, facing_sharpness, corridor_shift, timings_ms. Exit status 2 for unreadable or
unusable input.
"""

from __future__ import annotations

import argparse

from ugp_core.estimators import DEFAULT_ESTIMATOR, ESTIMATORS


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "register",
        help="register SOURCE onto TARGET (prints the 4x4 transform, target ~= T @ source)",
        description="Register two scans (KITTI .bin, .npy, .pcd, .ply, .las/.laz: the format comes "
        "from the extension) with the exported UGP model on the CPU.",
    )
    parser.add_argument("source", help="scan to move")
    parser.add_argument("target", help="reference scan")
    parser.add_argument(
        "--model",
        default=None,
        help="ONNX model (default: the bundled ugp_core/assets/ugp_compact.onnx)",
    )
    parser.add_argument(
        "--estimator",
        choices=ESTIMATORS,
        default=DEFAULT_ESTIMATOR,
        help=f"transform estimator (default {DEFAULT_ESTIMATOR})",
    )
    parser.add_argument(
        "--threads",
        type=int,
        default=None,
        help="onnxruntime intra-op threads (default: onnxruntime's choice)",
    )
    parser.add_argument(
        "--no-fallback",
        action="store_true",
        help="answer with --estimator alone, even when its answer is not ok (default: try the "
        "other estimators then, see ugp_core.pipeline.fallback)",
    )
    parser.add_argument("--json", action="store_true", help="print only the JSON result object")
    # Nothing runs after the answer is printed (see ugp_core.cli.main).
    parser.set_defaults(func=run, exit_at_once=True)


def _print_human(result) -> None:
    import numpy as np

    with np.printoptions(precision=6, suppress=True):
        print(f"transform (target ~= T @ source):\n{np.asarray(result.transform)}")
    print(
        f"ok: {result.ok}  confidence: {result.confidence:.3f}  inliers: {result.inliers} "
        f"of {result.num_correspondences} correspondences  ({result.estimator})"
    )
    if len(result.attempts) > 1:
        print(
            "attempts: "
            + ", ".join(
                f"{a.estimator} {a.confidence:.3f}{' ok' if a.ok else ''} ({a.time_ms:.0f} ms)"
                for a in result.attempts
            )
        )
    print(
        "timings (ms): " + ", ".join(f"{stage} {ms:.0f}" for stage, ms in result.timings_ms.items())
    )


def run(args: argparse.Namespace) -> int:
    import json
    import sys

    from ugp_core.io import PointCloudFormatError
    from ugp_core.pipeline import InvalidPointCloud, Registrar

    try:
        # One-shot runs on scans: there the encoder's arena is faster and peaks lower
        # (ugp_core.pipeline.onnx_encoder.OnnxEncoder); the service keeps it off.
        registrar = Registrar(args.model, num_threads=args.threads, memory_arena=True)
    except (FileNotFoundError, ValueError) as exc:  # a missing model or one that is not ours
        print(f"ugp register: {exc}", file=sys.stderr)
        return 2
    try:
        result = registrar.register(
            args.source, args.target, estimator=args.estimator, fallback=not args.no_fallback
        )
    except (FileNotFoundError, PointCloudFormatError, InvalidPointCloud) as exc:
        print(f"ugp register: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result.to_dict()))
    else:
        _print_human(result)
    return 0
