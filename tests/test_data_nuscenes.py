"""nuScenes reader on a tiny fixture written by the test: JSON tables + .pcd.bin (5 floats)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ugp_core.data import PairDataset, nuscenes_sequences
from ugp_core.geometry.se3 import apply_transform, inverse_transform
from ugp_core.io import PointCloudFormatError

VERSION = "v1.0-mini"


def _quaternion_wxyz(rotation: Rotation) -> list[float]:
    x, y, z, w = rotation.as_quat()
    return [w, x, y, z]


def _pose(translation, rotation: Rotation) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = rotation.as_matrix()
    out[:3, 3] = translation
    return out


@pytest.fixture()
def fixture_root(tmp_path):
    """One scene: 4 lidar key frames 12 m apart (written out of time order), one lidar sweep,
    one camera frame; plus a second scene with one key frame."""
    rng = np.random.default_rng(0)
    world = rng.uniform(-30, 30, (200, 3))
    tables = {
        name: []
        for name in ("scene", "sample", "sample_data", "ego_pose", "calibrated_sensor", "sensor")
    }
    tables["sensor"] = [
        {"token": "lidar", "channel": "LIDAR_TOP", "modality": "lidar"},
        {"token": "cam", "channel": "CAM_FRONT", "modality": "camera"},
    ]
    lidar_rotation = Rotation.from_euler("z", -90, degrees=True)
    tables["calibrated_sensor"] = [
        {
            "token": "cal-lidar",
            "sensor_token": "lidar",
            "translation": [0.94, 0.0, 1.84],
            "rotation": _quaternion_wxyz(lidar_rotation),
            "camera_intrinsic": [],
        },
        {
            "token": "cal-cam",
            "sensor_token": "cam",
            "translation": [1.7, 0.0, 1.5],
            "rotation": [1.0, 0.0, 0.0, 0.0],
            "camera_intrinsic": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
        },
    ]
    (tmp_path / "samples" / "LIDAR_TOP").mkdir(parents=True)
    truth = {}
    frames = [(k, True, "scene-a") for k in (2, 0, 3, 1)] + [(9, True, "scene-b")]
    for k, key, scene in frames + [(4, False, "scene-a")]:
        ego = _pose([12.0 * k, 1.0 * k, 0.1 * k], Rotation.from_euler("z", 5.0 * k, degrees=True))
        lidar = ego @ _pose([0.94, 0.0, 1.84], lidar_rotation)
        truth[k] = lidar
        tables["ego_pose"].append(
            {
                "token": f"ego-{k}",
                "timestamp": 1000 + k,
                "translation": list(ego[:3, 3]),
                "rotation": _quaternion_wxyz(Rotation.from_matrix(ego[:3, :3])),
            }
        )
        points = apply_transform(world, inverse_transform(lidar)).astype(np.float32)
        records = np.c_[points, rng.uniform(0, 255, len(points)), np.zeros(len(points))].astype(
            "<f4"
        )
        filename = f"samples/LIDAR_TOP/frame{k}.pcd.bin"
        records.tofile(tmp_path / filename)
        sample = f"sample-{k}" if key else "sample-3"
        if key:
            tables["sample"].append({"token": sample, "timestamp": 1000 + k, "scene_token": scene})
        tables["sample_data"].append(
            {
                "token": f"sd-{k}",
                "sample_token": sample,
                "ego_pose_token": f"ego-{k}",
                "calibrated_sensor_token": "cal-lidar",
                "timestamp": 1000 + k,
                "fileformat": "pcd",
                "is_key_frame": key,
                "filename": filename,
                "prev": "",
                "next": "",
            }
        )
    tables["sample_data"].append(
        {
            "token": "sd-cam",
            "sample_token": "sample-0",
            "ego_pose_token": "ego-0",
            "calibrated_sensor_token": "cal-cam",
            "timestamp": 1000,
            "fileformat": "jpg",
            "is_key_frame": True,
            "filename": "samples/CAM_FRONT/x.jpg",
            "prev": "",
            "next": "",
        }
    )
    tables["scene"] = [
        {"token": "scene-a", "name": "scene-0001", "nbr_samples": 4},
        {"token": "scene-b", "name": "scene-0002", "nbr_samples": 1},
    ]
    (tmp_path / VERSION).mkdir()
    for name, records in tables.items():
        (tmp_path / VERSION / f"{name}.json").write_text(json.dumps(records))
    return tmp_path, world, truth


def test_reader_orders_key_frames_and_composes_ego_and_sensor_poses(fixture_root):
    root, world, truth = fixture_root
    scene_a, scene_b = nuscenes_sequences(root, VERSION)
    assert (scene_a.name, scene_a.num_frames, scene_b.num_frames) == ("scene-0001", 4, 1)
    np.testing.assert_allclose(
        scene_a.lidar_poses(), np.stack([truth[k] for k in range(4)]), atol=1e-9
    )
    scan = scene_a.read_scan(2)
    assert scan.dtype == np.float32 and scan.shape == (len(world), 3)
    np.testing.assert_allclose(apply_transform(scan, truth[2]), world, atol=1e-4)
    assert nuscenes_sequences(root, VERSION, keyframes_only=False)[0].num_frames == 5


def test_reader_feeds_the_same_pair_objects(fixture_root):
    root, _, _ = fixture_root
    pairs = PairDataset(nuscenes_sequences(root, VERSION, scenes=["scene-0001"]), distance=20.0)
    assert [(p.source_index, p.target_index) for p in pairs] == [(0, 2)]  # 24 m, then 12 m < 20
    pair = pairs[0]
    assert pair.sequence == "scene-0001" and pair.distance >= 20.0
    np.testing.assert_allclose(apply_transform(pair.source, pair.transform), pair.target, atol=1e-3)


def test_malformed_scan_raises_the_format_error(fixture_root):
    root, _, _ = fixture_root
    (root / "samples" / "LIDAR_TOP" / "frame1.pcd.bin").write_bytes(np.zeros(7, "<f4").tobytes())
    sequence = nuscenes_sequences(root, VERSION, scenes=["scene-0001"])[0]
    with pytest.raises(PointCloudFormatError, match="frame1.pcd.bin"):
        sequence.read_scan(1)
