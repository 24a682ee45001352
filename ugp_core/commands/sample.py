"""`ugp sample`: where the bundled sample pair is, so examples run on any install.

    ugp register $(ugp sample) --json      # registers the two scans
    ugp sample --transform                 # the true 4 x 4 source -> target transform (JSON)

The pair is two simulated OS1-64 scans 10 m apart (KITTI .bin), installed with the package.
"""

from __future__ import annotations

import argparse
import json


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "sample",
        help="print the paths of the bundled sample pair",
        description="Print the source and target paths of the bundled sample pair (two simulated "
        "OS1-64 scans 10 m apart, KITTI .bin), separated by a space.",
    )
    parser.add_argument(
        "--transform",
        action="store_true",
        help="print the true source -> target transform as JSON instead",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ugp_core.assets import sample_pair

    pair = sample_pair()
    if args.transform:
        print(json.dumps({"transform": pair.transform.tolist(), "description": pair.description}))
    else:
        print(pair.source, pair.target)
    return 0
