"""Rebuild the real validation drives as scan folders (ugp_core.data.scan_folder) from git mirrors.

The drives are research-licensed (MulRan: CC BY-NC-SA 4.0) and never committed: this script
writes them under an ignored folder from local git mirrors of the public repositories that hold
them (a plain `git clone` of each, or any copy of its history):

    python -m bench.real_drives --mirror daxuanzi515/Fast-LIO2_SC-SLAM=/path/to/its/git/dir \\
        --out realdata

    realdata/mulran-riverside02/   MulRan Riverside02, Ouster OS1-64, 281 voxel-filtered SLAM
                                   keyframes (~13k points, body frame), optimised poses (KITTI 3x4)

Then `ugp eval --data realdata/mulran-riverside02 --protocol cross-distance --distances 10 20`.
Only for validation: never train on them.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm


@dataclass(frozen=True)
class RealDrive:
    name: str
    repository: str  # owner/name of the public repository
    scans: str  # folder of the scans inside it
    poses: str  # poses file inside it (12 or 16 numbers a line, one line a scan)
    sensor: str


DRIVES = (
    RealDrive(
        "mulran-riverside02",
        "daxuanzi515/Fast-LIO2_SC-SLAM",
        "output/new_Riverside02_bag_281/Scans",
        "output/new_Riverside02_bag_281/optimized_poses.txt",
        "os1-64",
    ),
)


def _git(mirror: Path, *args: str) -> bytes:
    return subprocess.run(["git", "-C", str(mirror), *args], check=True, capture_output=True).stdout


def write_drive(drive: RealDrive, mirror: Path, out: Path) -> Path:
    """OUT/<name>/{poses.txt, sensor.txt, scans/*} from the mirror's HEAD; returns the folder."""
    folder = out / drive.name
    (folder / "scans").mkdir(parents=True, exist_ok=True)
    names = _git(mirror, "ls-tree", "--name-only", f"HEAD:{drive.scans}").decode().split()
    for name in tqdm(sorted(names), desc=drive.name, unit="scan"):
        (folder / "scans" / name).write_bytes(_git(mirror, "show", f"HEAD:{drive.scans}/{name}"))
    (folder / "poses.txt").write_bytes(_git(mirror, "show", f"HEAD:{drive.poses}"))
    (folder / "sensor.txt").write_text(drive.sensor + "\n")
    return folder


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--mirror",
        action="append",
        default=[],
        metavar="OWNER/NAME=GIT_DIR",
        help="where a repository's git directory is (repeatable)",
    )
    parser.add_argument("--out", type=Path, default=Path("realdata"))
    args = parser.parse_args(argv)
    mirrors = dict(item.split("=", 1) for item in args.mirror)
    missing = [d.repository for d in DRIVES if d.repository not in mirrors]
    if missing:
        print(
            f"real_drives: no --mirror for {', '.join(missing)}; those drives are skipped",
            file=sys.stderr,
        )
    for drive in DRIVES:
        if drive.repository in mirrors:
            print(write_drive(drive, Path(mirrors[drive.repository]), args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
