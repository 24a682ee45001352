"""`ugp export`: a checkpoint (or an untrained model) -> ONNX encoder with metadata + parity check.

    ugp export models/ugp_compact.pt --out ugp_core/assets/ugp_compact.onnx
    ugp export --random-init compact --seed 0 --out /tmp/ugp_random.onnx   # untrained, for CI/bench

Exit status 1 (and nothing written) when the ONNX graph does not reproduce torch.
"""

from __future__ import annotations

import argparse


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "export",
        help="export a checkpoint to ONNX (with metadata and an ONNX-vs-torch parity check)",
        description="Trace the per-cloud encoder to ONNX (opset 17, dynamic point counts), store "
        "the config, dustbin, matching and confidence parameters, training summary and checkpoint "
        "sha256 as metadata, run onnx.checker and the parity check, then write --out.",
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "checkpoint", nargs="?", help="models/*.pt weights file or a training last.pt/best.pt"
    )
    source.add_argument(
        "--random-init",
        metavar="CONFIG",
        help="export an UNTRAINED model of this config (compact/paper)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="torch seed of --random-init weights (default 0)"
    )
    parser.add_argument("--out", required=True, help="output .onnx path")
    parser.add_argument("--opset", type=int, default=17, help="ONNX opset (default 17)")
    parser.add_argument(
        "--confidence",
        metavar="JSON",
        help="calibration file (default: <checkpoint stem>.confidence.json if present)",
    )
    parser.add_argument(
        "--matching",
        nargs="+",
        default=[],
        metavar="FIELD=VALUE",
        help=(
            "inference-time MatchingConfig fields replacing the checkpoint's, e.g. "
            "num_superpoint_correspondences=512"
        ),
    )
    parser.add_argument(
        "--parity-clouds",
        nargs="+",
        metavar="FILE",
        help=(
            "scans (any ugp_core.io format, >= 2 sizes) for the parity check instead of the "
            "built-in synthetic scans"
        ),
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import sys
    from pathlib import Path

    from export import ParityError, export_checkpoint, export_model, random_init_model
    from ugp_core.config import MatchingConfig
    from ugp_core.io import read_points

    clouds = None
    if args.parity_clouds:
        clouds = [(Path(path).name, read_points(path)) for path in args.parity_clouds]
    try:
        matching = MatchingConfig.parse_overrides(args.matching)
        if args.random_init:
            model = random_init_model(args.random_init, args.seed)
            result = export_model(
                model, args.out, clouds=clouds, opset=args.opset, matching=matching
            )
        else:
            result = export_checkpoint(
                args.checkpoint,
                args.out,
                confidence_file=args.confidence,
                clouds=clouds,
                opset=args.opset,
                matching=matching,
            )
    except ParityError as exc:
        print(f"ugp export: {exc}", file=sys.stderr)
        return 1
    except ValueError as exc:  # an unreadable checkpoint or a bad --matching item
        print(f"ugp export: {exc}", file=sys.stderr)
        return 2
    metadata = result.metadata
    calibrated = sorted(e for e, c in metadata["confidence"].items() if c["calibrated"])
    print(
        f"wrote {result.path} ({result.path.stat().st_size / 2**20:.1f} MiB) in "
        f"{result.seconds:.1f} s"
    )
    print(
        f"model {metadata['model_name']} {metadata['model_version']}, opset {metadata['opset']}, "
        f"dustbin {metadata['dustbin_score']:.4f}, confidence calibrated for: "
        f"{calibrated or 'none'}"
    )
    print(
        f"parity (relative tolerance {result.parity.tolerance:g}): max |onnx - torch| / max "
        f"|torch| = {result.parity.max_relative:.2e} (max |onnx - torch| = "
        f"{result.parity.max_abs:.2e})"
    )
    print(result.parity.summary())
    return 0
