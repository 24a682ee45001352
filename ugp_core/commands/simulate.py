"""`ugp simulate`: simulate one LiDAR drive into a KITTI odometry folder.

    ugp simulate OUT --sensor hdl64 --style urban --frames 200 --seed 7 --sequence 00

writes OUT/sequences/00/{velodyne/*.bin, calib.txt, times.txt, simulation.json} and
OUT/poses/00.txt; KittiSequence(OUT, "00") reads it like a real KITTI sequence.
"""

from __future__ import annotations

import argparse
import sys


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "simulate",
        help="simulate a LiDAR drive into a KITTI odometry folder",
        description="Generate a procedural world from --style and --seed, drive through it and "
        "write one scan a frame (10 Hz, ~1-2 m apart) in the KITTI odometry layout.",
    )
    parser.add_argument("out", help="dataset root (created if missing)")
    parser.add_argument(
        "--sensor", default="hdl64", help="hdl64 (KITTI-like), hdl32 (nuScenes-like) or vlp16"
    )
    parser.add_argument(
        "--style", default="urban", help="urban, suburban, rural, highway or boulevard"
    )
    parser.add_argument("--frames", type=int, default=100, help="number of scans (default 100)")
    parser.add_argument("--seed", type=int, default=0, help="world and drive seed (default 0)")
    parser.add_argument("--sequence", default="00", help="KITTI sequence id to write (default 00)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ugp_core.data.sensors import SENSORS
    from ugp_core.data.world.styles import STYLES

    if args.sensor not in SENSORS or args.style not in STYLES or args.frames < 1:
        print(
            f"ugp simulate: need --sensor in {sorted(SENSORS)}, --style in {sorted(STYLES)}, "
            f"--frames >= 1 (got {args.sensor!r}, {args.style!r}, {args.frames})",
            file=sys.stderr,
        )
        return 2
    from ugp_core.data.sequence import SimulationSpec, write_kitti_sequence

    spec = SimulationSpec(args.style, args.sensor, args.frames, args.seed)
    directory = write_kitti_sequence(args.out, args.sequence, spec)
    print(f"wrote {args.frames} {args.sensor} scans to {directory}")
    return 0
