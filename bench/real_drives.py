"""Rebuild the real validation drives as scan folders (ugp_core.data.scan_folder) from git mirrors.

The drives are research-licensed (MulRan: CC BY-NC-SA 4.0; BALM: a GPL-2.0 repository, its data
kept for research only) and never committed: this script writes them under an ignored folder from
local git mirrors of the public repositories that hold them (a plain `git clone` of each, or any
copy of its history):

    python -m bench.real_drives --mirror daxuanzi515/Fast-LIO2_SC-SLAM=/path/to/its/git/dir \\
        --mirror hku-mars/BALM=/path/to/its/git/dir --out realdata

    realdata/mulran-riverside02/   MulRan Riverside02, Ouster OS1-64, 281 voxel-filtered SLAM
                                   keyframes (~13k points, body frame), optimised poses (KITTI 3x4)
    realdata/balm-realworld/       BALM 2.0's real-world benchmark, Ouster OS0-64, 177 full scans
                                   (~70-80k points, sensor frame, 2 Hz), lidar poses (alidarPose.csv
                                   4x4 blocks, written as KITTI 3x4); 74 m of path in a ~20 x 20 m
                                   area, so pairs only up to ~15 m (5 m: 11, 10 m: 4, 20 m: none)

Each --mirror builds the drives of that repository; the others are skipped. Scans are renamed
to their frame index in natural order (full2 before full10): 000000.pcd, 000001.pcd, ...
Then `ugp eval --data realdata/mulran-riverside02 --protocol cross-distance --distances 10 20`.
Only for validation: never train on them.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Literal

import numpy as np
from tqdm import tqdm

from ugp_core.io import SUPPORTED_FORMATS

# How a drive's poses file is laid out (all sensor -> world):
#   "rows":      one pose a line, 12 (KITTI 3x4) or 16 (4x4) numbers, row-major; copied as it is
#   "balm-csv":  BALM's alidarPose.csv: each pose a 4x4 block of 4 comma-separated lines (row-major,
#                each line ending in a comma), the bottom-right entry the frame's time in s
#                instead of 1; written as KITTI 3x4 rows
PoseLayout = Literal["rows", "balm-csv"]


@dataclass(frozen=True)
class RealDrive:
    name: str
    repository: str  # owner/name of the public repository
    scans: str  # folder of the scans inside it
    poses: str  # poses file inside it, one pose a scan, laid out as pose_layout says
    sensor: str
    pose_layout: PoseLayout = "rows"


DRIVES = (
    RealDrive(
        "mulran-riverside02",
        "daxuanzi515/Fast-LIO2_SC-SLAM",
        "output/new_Riverside02_bag_281/Scans",
        "output/new_Riverside02_bag_281/optimized_poses.txt",
        "os1-64",
    ),
    RealDrive(
        "balm-realworld",
        "hku-mars/BALM",
        "datas/benchmark_realworld",  # full0.pcd ... full176.pcd beside the poses
        "datas/benchmark_realworld/alidarPose.csv",
        "os0-64",  # 90 deg vertical field of view: the points span +-45 deg of elevation
        pose_layout="balm-csv",
    ),
)


def _git(mirror: Path, *args: str) -> bytes:
    return subprocess.run(["git", "-C", str(mirror), *args], check=True, capture_output=True).stdout


def _natural_key(name: str) -> list[int | str]:
    """full2 before full10: digit runs compare as numbers."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name)]


def balm_csv_poses(text: str) -> np.ndarray:
    """(F, 4, 4) poses of a BALM alidarPose.csv (layout "balm-csv" above), last row 0 0 0 1."""
    rows = [line.strip().rstrip(",").split(",") for line in text.splitlines() if line.strip()]
    if not rows or len(rows) % 4 or any(len(row) != 4 for row in rows):
        raise ValueError("alidarPose.csv: expected 4x4 blocks of 4 comma-separated numbers")
    poses = np.asarray(rows, np.float64).reshape(-1, 4, 4)
    if not np.all(poses[:, 3, :3] == 0.0):
        raise ValueError("alidarPose.csv: a block's last row is not 0, 0, 0, time")
    poses[:, 3, 3] = 1.0  # was the frame's time
    return poses


def kitti_rows(poses: np.ndarray) -> str:
    """One KITTI 3x4 row-major line a pose."""
    return "".join(" ".join(f"{v:.9g}" for v in pose[:3].reshape(-1)) + "\n" for pose in poses)


def write_drive(drive: RealDrive, mirror: Path, out: Path) -> Path:
    """OUT/<name>/{poses.txt, sensor.txt, scans/NNNNNN.*} from the mirror's HEAD; returns the
    folder. Scans are taken in natural name order and renamed to their frame index."""
    poses_bytes = _git(mirror, "show", f"HEAD:{drive.poses}")
    if drive.pose_layout == "balm-csv":
        poses_text = kitti_rows(balm_csv_poses(poses_bytes.decode()))
    else:
        poses_text = poses_bytes.decode()
    num_poses = sum(1 for line in poses_text.splitlines() if line.strip())
    names = _git(mirror, "ls-tree", "--name-only", f"HEAD:{drive.scans}").decode().split()
    names = sorted(
        (n for n in names if PurePosixPath(n).suffix.lower().lstrip(".") in SUPPORTED_FORMATS),
        key=_natural_key,
    )
    if len(names) != num_poses:
        raise ValueError(f"{drive.name}: {len(names)} scans but {num_poses} poses")
    folder = out / drive.name
    (folder / "scans").mkdir(parents=True, exist_ok=True)
    for index, name in enumerate(tqdm(names, desc=drive.name, unit="scan")):
        scan = _git(mirror, "show", f"HEAD:{drive.scans}/{name}")
        (folder / "scans" / f"{index:06d}{PurePosixPath(name).suffix.lower()}").write_bytes(scan)
    (folder / "poses.txt").write_text(poses_text)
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
