"""The test data an evaluation reads, by sensor: KITTI-layout roots (real or simulated) and
nuScenes folders.

`--data ROOT` may be
- a KITTI-layout root (ROOT/sequences, ROOT/poses): its test split (splits.json of a simulated
  dataset, else KITTI's 08-10), or every sequence with poses when none of those exist;
- a dataset folder with one KITTI-layout root per sensor (`ugp dataset` output: ROOT/hdl64,
  ROOT/hdl32): the cross-sensor protocol uses each; other protocols need --sensor when there is
  more than one;
- a nuScenes folder (ROOT/v1.0-*/scene.json): a 32-beam test set of the given scenes (default:
  the mini split's val scenes for v1.0-mini, else every scene);
- a scan folder (ROOT/poses.txt + scans in any readable format, ugp_core.data.scan_folder), or a
  folder of them: one drive each, grouped by sensor; their pairs' poses are checked by ICP.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ugp_core.data import KittiSequence, LidarSequence, nuscenes_sequences, read_splits
from ugp_core.data.nuscenes import NUSCENES_MINI_SPLITS
from ugp_core.data.scan_folder import ScanFolderSequence, is_scan_folder

REAL_KITTI_SENSOR = "hdl64"  # a KITTI-layout root with no simulation metadata is real KITTI
NUSCENES_SENSOR = "hdl32"  # nuScenes' LIDAR_TOP is a Velodyne HDL-32E
TEST_SPLIT = "test"


@dataclass(frozen=True)
class TestData:
    name: str  # the root's folder name (or the sensor for multi-sensor folders)
    sensor: str
    sequences: tuple[LidarSequence, ...]


def _is_kitti_root(path: Path) -> bool:
    return (path / "sequences").is_dir() and (path / "poses").is_dir()


def kitti_root_sensor(root: Path) -> str:
    """dataset.json's sensor, else the first sequence's simulation.json sensor, else hdl64."""
    dataset = root / "dataset.json"
    if dataset.exists():
        return str(json.loads(dataset.read_text())["sensor"])
    for spec in sorted((root / "sequences").glob("*/simulation.json")):
        return str(json.loads(spec.read_text())["sensor"])
    return REAL_KITTI_SENSOR


def available_sequences(root: Path) -> list[str]:
    """Sequences of a KITTI-layout root that have ground-truth poses, sorted."""
    return sorted(
        path.stem
        for path in (root / "poses").glob("*.txt")
        if (root / "sequences" / path.stem).is_dir()
    )


def kitti_test_data(root: Path, sequences: Sequence[str] | None = None) -> TestData:
    available = available_sequences(root)
    if sequences is None:
        sequences = [
            name for name in read_splits(root).get(TEST_SPLIT, []) if name in available
        ] or available
    missing = sorted(set(sequences) - set(available))
    if missing or not sequences:
        raise FileNotFoundError(f"{root}: no sequences with poses named {missing or 'at all'}")
    return TestData(
        root.name, kitti_root_sensor(root), tuple(KittiSequence(root, name) for name in sequences)
    )


def nuscenes_test_data(root: Path, sequences: Sequence[str] | None = None) -> TestData:
    versions = sorted(path.parent.name for path in root.glob("v1.0-*/scene.json"))
    version = versions[0]
    if sequences is None and version == "v1.0-mini":
        sequences = NUSCENES_MINI_SPLITS["mini_val"]
    return TestData(root.name, NUSCENES_SENSOR, tuple(nuscenes_sequences(root, version, sequences)))


def scan_folder_test_data(
    folders: Sequence[Path], sequences: Sequence[str] | None
) -> dict[str, TestData]:
    """sensor -> TestData of the scan folders (those named in `sequences`, if given)."""
    drives = [
        ScanFolderSequence(path) for path in folders if sequences is None or path.name in sequences
    ]
    if not drives:
        raise FileNotFoundError(f"no scan folder named {list(sequences or [])}")
    by_sensor: dict[str, list[ScanFolderSequence]] = {}
    for drive in drives:
        by_sensor.setdefault(drive.sensor, []).append(drive)
    return {sensor: TestData(sensor, sensor, tuple(group)) for sensor, group in by_sensor.items()}


def open_test_data(root: str | Path, sequences: Sequence[str] | None = None) -> dict[str, TestData]:
    """sensor -> test data found under root (see module docstring). Raises FileNotFoundError."""
    root = Path(root)
    if is_scan_folder(root):
        return scan_folder_test_data([root], sequences)
    if root.is_dir() and any(is_scan_folder(path) for path in root.iterdir()):
        return scan_folder_test_data(
            sorted(p for p in root.iterdir() if is_scan_folder(p)), sequences
        )
    if _is_kitti_root(root):
        data = kitti_test_data(root, sequences)
        return {data.sensor: data}
    if any(root.glob("v1.0-*/scene.json")):
        data = nuscenes_test_data(root, sequences)
        return {data.sensor: data}
    children = (
        sorted(path for path in root.iterdir() if _is_kitti_root(path)) if root.is_dir() else []
    )
    found = {}
    for child in children:
        data = kitti_test_data(child, sequences)
        found[data.sensor] = data
    if not found:
        raise FileNotFoundError(
            f"{root}: neither a KITTI-layout root, a folder of them, a nuScenes "
            "folder, nor a scan folder (poses.txt + scans)"
        )
    return found


def select_test_data(
    found: dict[str, TestData], sensor: str | None, wanted: str | None
) -> TestData | None:
    """The test data of a condition: its own sensor (None when absent), else --sensor `wanted`,
    else the only one. Raises ValueError when the choice is ambiguous or `wanted` is missing."""
    if sensor is not None:
        return found.get(sensor)
    if wanted is not None:
        if wanted not in found:
            raise ValueError(f"no {wanted} test data; found {sorted(found)}")
        return found[wanted]
    if len(found) > 1:
        raise ValueError(
            f"test data for several sensors ({', '.join(sorted(found))}): choose one with --sensor"
        )
    return next(iter(found.values()))
