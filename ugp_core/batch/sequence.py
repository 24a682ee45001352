"""The pairs of a KITTI-layout sequence at one distance (GeoTransformer protocol), as a manifest.

Ground truth from the sequence's poses: T = inv(pose_j) @ pose_i maps scan i into scan j's frame.
Pair ids are "SEQ/IIIIII-JJJJJJ".
"""

from __future__ import annotations

from pathlib import Path

from ugp_core.batch.manifest import PairSpec
from ugp_core.data.kitti import KittiSequence
from ugp_core.data.pairs import make_pair_indices, relative_transform


def sequence_pairs(root: str | Path, sequence: str, distance: float) -> list[PairSpec]:
    """Pairs (i, j) of make_pair_indices at `distance` metres, in frame order."""
    drive = KittiSequence(root, sequence)
    poses = drive.lidar_poses()
    # The same sorted listing KittiSequence reads scans from (it checks one scan per pose).
    scans = sorted((drive.directory / "velodyne").glob("*.bin"))
    return [
        PairSpec(
            pair_id=f"{drive.name}/{i:06d}-{j:06d}",
            source=str(scans[i]),
            target=str(scans[j]),
            transform=relative_transform(poses[i], poses[j]),
        )
        for i, j in make_pair_indices(poses, distance)
    ]
