"""`ugp view`: a bird's-eye picture of two scans before and after registration.

    ugp view 000000.bin 000010.bin --out pair.png                  # registers with the model
    ugp view a.pcd b.pcd --transform T.json --out pair.png         # draws a known transform
    ugp view a.bin b.bin --correspondences --out pair.png          # + the model's matches

T.json: a 4x4 matrix, 16 numbers row-major, or an object with a "transform" key (the output of
`ugp register --json`, a batch or eval record). Also writes OUT.json beside the PNG with the
transform drawn and the mean nearest-neighbour distance of the source to the target before and
after it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ugp_core.commands.batch import add_registrar_options, registrar_spec


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "view",
        help="draw two scans before/after registration (BEV PNG)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("source", help="source scan (.bin, .npy, .pcd, .ply, .las/.laz)")
    parser.add_argument("target", help="target scan")
    parser.add_argument(
        "--transform", default=None, help="JSON file with the transform (default: register)"
    )
    parser.add_argument(
        "--correspondences", action="store_true", help="draw the model's correspondences"
    )
    parser.add_argument("--out", required=True, help="PNG path")
    add_registrar_options(parser)
    parser.set_defaults(func=run)


def read_transform_file(path: str | Path):
    """(4, 4) float64 from a JSON file (see the module docstring)."""
    from ugp_core.batch.manifest import parse_transform

    value = json.loads(Path(path).read_text())
    if isinstance(value, dict):
        value = value["transform"]
    return parse_transform(value)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ugp_core.io import read_points
    from ugp_core.visualization import mean_nearest_neighbor_distance, render_registration_bev

    source, target = read_points(args.source), read_points(args.target)
    correspondences = None
    title = f"{Path(args.source).name} -> {Path(args.target).name}"
    if args.transform is not None:
        transform = read_transform_file(args.transform)
        origin = str(args.transform)
    if args.transform is None or args.correspondences:
        registrar = registrar_spec(args).build()
        registration = registrar.match(
            registrar.encode(source),
            registrar.encode(target),
            estimator=args.estimator,
            return_correspondences=args.correspondences,
        )
        correspondences = registration.correspondences
        if args.transform is None:
            transform = np.asarray(registration.transform, np.float64)
            origin = "registrar"
            title += f" (ok={registration.ok}, confidence {registration.confidence:.2f})"
    before = mean_nearest_neighbor_distance(source, target, np.eye(4))
    after = mean_nearest_neighbor_distance(source, target, transform)
    title += f"\nmean NN distance: before {before:.2f} m, after {after:.2f} m"
    out = render_registration_bev(
        source, target, transform, args.out, correspondences=correspondences, title=title
    )
    details = {
        "source": str(args.source),
        "target": str(args.target),
        "transform": transform.tolist(),
        "transform_from": origin,
        "mean_nn_distance_before_m": before,
        "mean_nn_distance_after_m": after,
    }
    out.with_suffix(".json").write_text(json.dumps(details, indent=2) + "\n")
    print(f"wrote {out} (mean NN distance {before:.2f} m before, {after:.2f} m after)")
    return 0
