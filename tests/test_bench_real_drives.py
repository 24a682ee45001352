"""Real-drive assembly (bench.real_drives): BALM's pose blocks become KITTI rows that read back as
the same poses, malformed blocks are refused, and scans are taken in frame order."""

from __future__ import annotations

import numpy as np
import pytest

from bench.real_drives import _natural_key, balm_csv_poses, kitti_rows
from ugp_core.geometry.se3 import make_transform, rotation_about_z


def _balm_block(pose: np.ndarray, time: float) -> str:
    block = pose.copy()
    block[3, 3] = time
    return "".join(",".join(f"{v:.12g}" for v in row) + ",\n" for row in block)


def test_balm_poses_round_trip_through_kitti_rows():
    poses = [
        make_transform(rotation_about_z(np.deg2rad(angle)), np.array([x, -2.0, 0.3]))
        for angle, x in ((0.0, 0.0), (35.0, 4.5), (-120.0, 9.25))
    ]
    text = "".join(_balm_block(p, 1630000000.0 + 0.5 * i) for i, p in enumerate(poses))
    parsed = balm_csv_poses(text)
    assert parsed.shape == (3, 4, 4)
    np.testing.assert_allclose(parsed, np.stack(poses), atol=1e-9)
    rows = np.loadtxt(kitti_rows(parsed).splitlines()).reshape(-1, 3, 4)
    np.testing.assert_allclose(rows, np.stack(poses)[:, :3], atol=1e-8)


@pytest.mark.parametrize(
    "text",
    [
        "1,0,0,0,\n0,1,0,0,\n0,0,1,0,\n",  # three rows: not a block
        "1,0,0,0,\n0,1,0,0,\n0,0,1,0,\n0,1,0,5,\n",  # last row not 0 0 0 time
        "1,0,0,\n0,1,0,\n0,0,1,\n0,0,0,\n",  # three numbers a row
    ],
)
def test_malformed_balm_poses_are_refused(text):
    with pytest.raises(ValueError, match="alidarPose.csv"):
        balm_csv_poses(text)


def test_scans_sort_in_frame_order():
    names = ["full10.pcd", "full2.pcd", "full1.pcd", "full100.pcd", "full0.pcd"]
    assert sorted(names, key=_natural_key) == [
        "full0.pcd",
        "full1.pcd",
        "full2.pcd",
        "full10.pcd",
        "full100.pcd",
    ]
