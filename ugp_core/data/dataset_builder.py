"""Generate a simulated dataset preset (all splits, one KITTI-layout root per sensor).

Needs the simulator (open3d); reading the result does not (see splits.split_sequences).
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path

from ugp_core.data.sequence import SimulationSpec, write_kitti_sequence
from ugp_core.data.splits import SPLIT_NAMES, SPLITS_FILE, DatasetPreset


def _complete(directory: Path, spec: SimulationSpec) -> bool:
    """True when a sequence was already simulated with this exact spec (resume support)."""
    meta = directory / "simulation.json"
    if not meta.exists() or json.loads(meta.read_text()) != json.loads(json.dumps(asdict(spec))):
        return False
    return len(list((directory / "velodyne").glob("*.bin"))) == spec.num_frames


def generate_dataset(
    out: str | os.PathLike,
    preset: DatasetPreset,
    sensors: tuple[str, ...],
    progress: bool = True,
    splits: tuple[str, ...] = SPLIT_NAMES,
) -> dict[str, Path]:
    """Simulate every sequence of a preset's `splits` for each sensor into OUT/<sensor>/ (KITTI
    layout + splits.json + dataset.json). Sequences already complete with the same spec are
    skipped; splits.json lists the splits whose sequences are all complete."""
    unknown = sorted(set(splits) - set(SPLIT_NAMES))
    if unknown:
        raise ValueError(f"unknown splits {unknown}; expected some of {list(SPLIT_NAMES)}")
    roots = {}
    for sensor in sensors:
        root = Path(out) / sensor
        root.mkdir(parents=True, exist_ok=True)
        complete: dict[str, bool] = {}
        for plan in preset.plans:
            spec = SimulationSpec(plan.style, sensor, plan.num_frames, plan.world_seed)
            done = _complete(root / "sequences" / plan.sequence, spec)
            if not done and plan.split in splits:
                write_kitti_sequence(root, plan.sequence, spec, progress=progress)
                done = True
            complete[plan.split] = complete.get(plan.split, True) and done
        (root / SPLITS_FILE).write_text(
            json.dumps(
                {split: preset.split(split) for split in SPLIT_NAMES if complete.get(split)},
                indent=2,
            )
            + "\n"
        )
        (root / "dataset.json").write_text(
            json.dumps(
                {
                    "preset": preset.name,
                    "sensor": sensor,
                    "sequences": [asdict(p) for p in preset.plans],
                },
                indent=2,
            )
            + "\n"
        )
        roots[sensor] = root
    return roots
