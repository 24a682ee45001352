"""`ugp dataset`: generate the simulated train / val / test sets of a preset.

    ugp dataset data/sim --preset standard --sensors hdl64 hdl32

writes one KITTI-layout root per sensor (data/sim/hdl64, data/sim/hdl32) with splits.json
(train/val/test sequence ids from disjoint worlds) and dataset.json (the plan). Sequences already
complete are skipped, so an interrupted run resumes.
"""

from __future__ import annotations

import argparse
import sys


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "dataset",
        help="generate the simulated train/val/test datasets",
        description="Simulate every sequence of a preset (see ugp_core.data.splits.PRESETS) "
        "for each sensor; see docs/data.md.",
    )
    parser.add_argument("out", help="output folder; one KITTI-layout root per sensor inside")
    parser.add_argument("--preset", default="standard", help="standard (default) or small")
    parser.add_argument(
        "--sensors", nargs="+", default=["hdl64"], help="sensor models (default hdl64)"
    )
    parser.add_argument(
        "--splits",
        nargs="+",
        default=["train", "val", "test"],
        choices=("train", "val", "test"),
        help="which splits to simulate (default all)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ugp_core.data.sensors import SENSORS
    from ugp_core.data.splits import PRESETS

    unknown = [s for s in args.sensors if s not in SENSORS]
    if args.preset not in PRESETS or unknown:
        print(
            f"ugp dataset: need --preset in {sorted(PRESETS)} and --sensors from {sorted(SENSORS)} "
            f"(got {args.preset!r}, {args.sensors})",
            file=sys.stderr,
        )
        return 2
    from ugp_core.data.dataset_builder import generate_dataset

    preset = PRESETS[args.preset]
    for sensor, root in generate_dataset(
        args.out, preset, tuple(args.sensors), splits=tuple(args.splits)
    ).items():
        print(
            f"{sensor}: {len(preset.plans)} sequences in {root} (splits in {root / 'splits.json'})"
        )
    return 0
