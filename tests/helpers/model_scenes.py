"""Small synthetic outdoor scenes and scan pairs for the model tests (numpy only).

A scene is a ground plane with boxes (building/car faces) and vertical poles. A "scan" samples the
scene's surfaces independently (so the two clouds of a pair never share exact points) within a
radius of its sensor, and is expressed in that sensor's frame. Pair transform T maps source-frame
points into the target frame (target ~= T @ source), as everywhere in ugp_core.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ugp_core.config import LossConfig, MatchingConfig, ModelConfig, PreprocessConfig, UGPConfig
from ugp_core.geometry import (
    BEVConfig,
    PyramidConfig,
    apply_transform,
    make_transform,
    rotation_about_z,
)


@dataclass(frozen=True)
class Scene:
    boxes: np.ndarray  # (B, 2, 3) min / max corners
    poles: np.ndarray  # (P, 3) x, y, height
    extent: float  # ground covers [-extent, extent]^2


def make_scene(
    rng: np.random.Generator, extent: float = 40.0, num_boxes: int = 14, num_poles: int = 20
) -> Scene:
    centres = rng.uniform(-extent * 0.8, extent * 0.8, (num_boxes, 2))
    sizes = rng.uniform([2.0, 2.0, 1.5], [9.0, 9.0, 8.0], (num_boxes, 3))
    lo = np.concatenate([centres - sizes[:, :2] / 2, np.zeros((num_boxes, 1))], axis=1)
    hi = np.concatenate([centres + sizes[:, :2] / 2, sizes[:, 2:]], axis=1)
    poles = np.concatenate(
        [
            rng.uniform(-extent * 0.9, extent * 0.9, (num_poles, 2)),
            rng.uniform(3.0, 8.0, (num_poles, 1)),
        ],
        axis=1,
    )
    return Scene(boxes=np.stack([lo, hi], axis=1), poles=poles, extent=extent)


def sample_scene(scene: Scene, rng: np.random.Generator, num_points: int) -> np.ndarray:
    """(num_points, 3) float64 points drawn on the ground (half), box faces and poles."""
    n_ground = num_points // 2
    n_poles = num_points // 10
    n_boxes = num_points - n_ground - n_poles
    ground = np.concatenate(
        [
            rng.uniform(-scene.extent, scene.extent, (n_ground, 2)),
            rng.normal(0, 0.02, (n_ground, 1)),
        ],
        axis=1,
    )
    box = scene.boxes[rng.integers(len(scene.boxes), size=n_boxes)]
    u = rng.uniform(size=(n_boxes, 3))
    on_box = box[:, 0] + u * (box[:, 1] - box[:, 0])
    face = rng.integers(5, size=n_boxes)  # 4 walls + roof
    axis = np.where(face < 2, 0, np.where(face < 4, 1, 2))
    side = np.where(face % 2 == 0, 0, 1)
    side = np.where(face == 4, 1, side)
    on_box[np.arange(n_boxes), axis] = box[np.arange(n_boxes), side, axis]
    pole = scene.poles[rng.integers(len(scene.poles), size=n_poles)]
    angle = rng.uniform(0, 2 * np.pi, n_poles)
    on_pole = np.stack(
        [
            pole[:, 0] + 0.2 * np.cos(angle),
            pole[:, 1] + 0.2 * np.sin(angle),
            rng.uniform(0, 1, n_poles) * pole[:, 2],
        ],
        axis=1,
    )
    return np.concatenate([ground, on_box, on_pole], axis=0)


def scan_pair(
    seed: int, num_points: int = 6000, radius: float = 30.0, offset: float = 5.0, yaw: float = 0.4
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(source (N, 3) float32, target (M, 3) float32, T (4, 4) float64) with target ~= T @ source.

    Source sensor at the scene origin, target sensor `offset` m along x, rotated by `yaw` rad."""
    rng = np.random.default_rng(seed)
    scene = make_scene(rng)
    src_pose = make_transform(np.eye(3), np.zeros(3))
    tgt_pose = make_transform(rotation_about_z(yaw), np.array([offset, 0.0, 0.0]))
    clouds = []
    for pose in (src_pose, tgt_pose):
        points = sample_scene(scene, rng, num_points * 3)
        near = np.linalg.norm(points[:, :2] - pose[:2, 3], axis=1) < radius
        points = points[near][:num_points]
        clouds.append(apply_transform(points, np.linalg.inv(pose)).astype(np.float32))
    transform = np.linalg.inv(tgt_pose) @ src_pose
    return clouds[0], clouds[1], transform


def tiny_config(**model_overrides) -> UGPConfig:
    """A UGPConfig small enough for unit tests (seconds), same architecture as the presets."""
    model = dict(
        init_dim=8,
        group_norm=4,
        fine_dim=16,
        bev_stem_dim=4,
        bev_dims=(4, 4, 8),
        hidden_dim=16,
        num_heads=2,
        coarse_dim=16,
    )
    model.update(model_overrides)
    return UGPConfig(
        name="tiny",
        description="unit-test size",
        preprocess=PreprocessConfig(
            pyramid=PyramidConfig(neighbor_limits=(16, 16, 16, 16, 16)),
            bev=BEVConfig(image_size=128, resolution=0.5, num_poolings=3),
            max_points_per_node=24,
        ),
        model=ModelConfig(**model),
        matching=MatchingConfig(sinkhorn_iterations=50),
        loss=LossConfig(num_fine_targets=16, sinkhorn_iterations=50),
    )


def pair_inputs(
    config: UGPConfig, seed: int = 0, num_points: int = 2000, radius: float = 15.0, **pair_kwargs
):
    """(src CloudInputs, tgt CloudInputs, T, PairSupervision) of scan_pair(seed, ...)."""
    from ugp_core.model.supervision import build_pair_supervision
    from ugp_core.preprocess import preprocess_cloud

    src, tgt, transform = scan_pair(seed, num_points, radius, **pair_kwargs)
    src_inputs = preprocess_cloud(src, config.preprocess)
    tgt_inputs = preprocess_cloud(tgt, config.preprocess)
    supervision = build_pair_supervision(
        src_inputs, tgt_inputs, transform, config.loss, np.random.default_rng(seed)
    )
    return src_inputs, tgt_inputs, transform, supervision
