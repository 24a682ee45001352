"""Helpers for the training tests (no tests here): a tiny KITTI-layout dataset and a tiny model.

The world is a few hundred square metres of analytic surfaces (ground, walls, poles) sampled
densely; each frame is the part within SCAN_RADIUS of a sensor driving along x, randomly thinned
so that no two scans share their points, expressed in the sensor frame. Clouds of ~1.5k points
keep a training iteration of the tiny model well under a second.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ugp_core.config import LossConfig, PreprocessConfig, UGPConfig, get_config
from ugp_core.data.kitti import (
    KITTI_TR_VELO_TO_CAM,
    lidar_to_cam_poses,
    write_calib,
    write_poses,
    write_scan,
)
from ugp_core.geometry import BEVConfig, apply_transform, inverse_transform, transform_from_euler

SCAN_RADIUS = 18.0  # m
FRAME_SPACING = 1.0  # m driven between frames
KEEP_FRACTION = 0.7  # share of the world points within range that one scan sees
PAIR_DISTANCE = 3.0  # m: pairs (0, 3), (3, 6), ... of a sequence


def tiny_world(rng: np.random.Generator) -> np.ndarray:
    """(P, 3) float32: ground + walls + poles over x in [-20, 40], y in [-20, 20]."""
    gx, gy = np.meshgrid(np.arange(-20, 40, 0.8), np.arange(-20, 20, 0.8))
    ground = np.stack([gx.ravel(), gy.ravel(), 0.05 * np.sin(gx.ravel() / 3.0)], axis=1)
    parts = [ground]
    for _ in range(8):  # walls of random length/orientation
        centre = rng.uniform([-15, -15], [35, 15])
        yaw = rng.uniform(0, np.pi)
        along, up = np.meshgrid(np.arange(-4, 4, 0.4), np.arange(0.2, 3.0, 0.4))
        wall = np.stack([along.ravel(), np.zeros(along.size), up.ravel()], axis=1)
        parts.append(apply_transform(wall, transform_from_euler(0, 0, yaw, (*centre, 0.0))))
    for _ in range(12):  # poles
        x, y = rng.uniform([-15, -15], [35, 15])
        z = np.arange(0.2, 5.0, 0.3)
        parts.append(np.stack([np.full_like(z, x), np.full_like(z, y), z], axis=1))
    return np.concatenate(parts).astype(np.float32)


def write_tiny_dataset(root: Path, num_frames: int = 10, seed: int = 0) -> Path:
    """Two sequences (00 train, 01 val) of `num_frames` frames in KITTI layout + splits.json."""
    rng = np.random.default_rng(seed)
    for sequence in ("00", "01"):
        world = tiny_world(rng)
        lidar_poses = np.stack(
            [
                transform_from_euler(
                    0, 0, 0.05 * np.sin(f), (FRAME_SPACING * f, 0.3 * np.cos(f), 1.7)
                )
                for f in range(num_frames)
            ]
        )
        velodyne = root / "sequences" / sequence / "velodyne"
        velodyne.mkdir(parents=True)
        for frame, pose in enumerate(lidar_poses):
            local = apply_transform(world, inverse_transform(pose))
            visible = (np.linalg.norm(local[:, :2], axis=1) < SCAN_RADIUS) & (
                rng.random(len(local)) < KEEP_FRACTION
            )
            xyzi = np.concatenate(
                [local[visible], np.zeros((visible.sum(), 1), np.float32)], axis=1
            )
            write_scan(velodyne / f"{frame:06d}.bin", xyzi.astype(np.float32))
        write_calib(root / "sequences" / sequence / "calib.txt", KITTI_TR_VELO_TO_CAM)
        (root / "poses").mkdir(exist_ok=True)
        write_poses(
            root / "poses" / f"{sequence}.txt",
            lidar_to_cam_poses(lidar_poses, KITTI_TR_VELO_TO_CAM),
        )
    (root / "splits.json").write_text(json.dumps({"train": ["00"], "val": ["01"], "test": []}))
    return root


def tiny_config() -> UGPConfig:
    """The compact preset made smaller still (the tests check the training system, not accuracy)."""
    return get_config("compact").replace(
        name="tiny",
        model={
            "init_dim": 8,
            "group_norm": 4,
            "fine_dim": 16,
            "bev_stem_dim": 4,
            "bev_dims": (4, 4, 8),
            "hidden_dim": 16,
            "num_heads": 2,
            "coarse_dim": 16,
        },
        loss=LossConfig(num_fine_targets=8, sinkhorn_iterations=10),
        preprocess=PreprocessConfig(bev=BEVConfig(image_size=128), max_points_per_node=32),
    )
