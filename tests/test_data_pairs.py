"""Pair protocol, ground-truth transforms, PairDataset, KITTI calibration handling, splits."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ugp_core.data import (
    KITTI_SPLITS,
    PRESETS,
    AugmentConfig,
    KittiSequence,
    PairDataset,
    make_pair_indices,
    read_splits,
    relative_transform,
)
from ugp_core.data.kitti import (
    KITTI_TR_VELO_TO_CAM,
    lidar_to_cam_poses,
    orthonormalized,
    write_calib,
    write_poses,
    write_scan,
)
from ugp_core.geometry.se3 import apply_transform, inverse_transform, random_transform


def _drive(rng: np.random.Generator, frames: int, stop_every: int = 0) -> np.ndarray:
    """(F, 4, 4) poses of a wandering drive with 0-2.5 m steps (0 = standing still)."""
    headings = np.cumsum(rng.normal(0.0, 0.2, frames))
    steps = rng.uniform(0.0, 2.5, frames)
    if stop_every:
        steps[::stop_every] = 0.0
    directions = np.c_[np.cos(headings), np.sin(headings), rng.normal(0, 0.02, frames)]
    positions = np.cumsum(directions * steps[:, None], axis=0)
    poses = np.stack([random_transform(rng, 0.0, max_angle_deg=20.0) for _ in range(frames)])
    poses[:, :3, 3] = positions
    return poses


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    frames=st.integers(2, 120),
    distance=st.sampled_from([10.0, 20.0, 30.0, 40.0]),
    stop_every=st.sampled_from([0, 3, 7]),
)
def test_pairs_follow_the_walk_protocol(seed, frames, distance, stop_every):
    poses = _drive(np.random.default_rng(seed), frames, stop_every)
    positions = poses[:, :3, 3]
    pairs = make_pair_indices(poses, distance)
    current = 0
    for i, j in pairs:
        assert i == current < j  # the walk starts at 0 and continues from each target
        gaps = np.linalg.norm(positions[i + 1 : j + 1] - positions[i], axis=1)
        assert gaps[-1] >= distance and np.all(gaps[:-1] < distance)  # first frame far enough
        current = j
    # After the last pair no later frame is far enough from the walk's position.
    assert np.all(np.linalg.norm(positions[current + 1 :] - positions[current], axis=1) < distance)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_relative_transform_maps_source_into_target(seed):
    rng = np.random.default_rng(seed)
    pose_source, pose_target = random_transform(rng, 50.0), random_transform(rng, 50.0)
    world = rng.uniform(-30, 30, (50, 3))
    source = apply_transform(world, inverse_transform(pose_source))
    target = apply_transform(world, inverse_transform(pose_target))
    np.testing.assert_allclose(
        apply_transform(source, relative_transform(pose_source, pose_target)), target, atol=1e-9
    )


class _WorldSequence:
    """A fake posed sequence that sees the same static world points from every pose."""

    def __init__(self, poses: np.ndarray, world: np.ndarray) -> None:
        self._poses, self._world = poses, world

    name = "fake"

    @property
    def num_frames(self) -> int:
        return len(self._poses)

    def lidar_poses(self) -> np.ndarray:
        return self._poses

    def read_scan(self, index: int) -> np.ndarray:
        return apply_transform(self._world, inverse_transform(self._poses[index])).astype(
            np.float32
        )


def test_pair_dataset_ground_truth_and_augmentation_stay_exact():
    rng = np.random.default_rng(4)
    sequence = _WorldSequence(_drive(rng, 80), rng.uniform(-40, 40, (500, 3)))
    plain = PairDataset([sequence], distance=10.0)
    augmented = PairDataset(
        [sequence], distance=10.0, augment=AugmentConfig(noise_sigma=0.0), seed=9
    )
    assert len(plain) == len(augmented) == len(make_pair_indices(sequence.lidar_poses(), 10.0)) > 2
    for item in range(len(plain)):
        for pair in (plain[item], augmented[item]):
            np.testing.assert_allclose(
                apply_transform(pair.source, pair.transform), pair.target, atol=2e-3
            )
            assert pair.distance >= 10.0
    first = augmented[1].source
    np.testing.assert_array_equal(
        augmented[1].source, first
    )  # deterministic per (seed, epoch, item)
    augmented.set_epoch(1)
    assert not np.allclose(augmented[1].source, first)


def test_kitti_reader_converts_cam0_poses_with_the_calibration(tmp_path):
    rng = np.random.default_rng(2)
    lidar_poses = _drive(rng, 5)
    tr = orthonormalized(np.vstack([KITTI_TR_VELO_TO_CAM, [0, 0, 0, 1]]))
    (tmp_path / "sequences" / "07" / "velodyne").mkdir(parents=True)
    (tmp_path / "poses").mkdir()
    write_calib(tmp_path / "sequences" / "07" / "calib.txt", tr)
    cam = lidar_to_cam_poses(lidar_poses, tr)
    write_poses(tmp_path / "poses" / "07.txt", cam)
    for index in range(5):
        write_scan(
            tmp_path / "sequences" / "07" / "velodyne" / f"{index:06d}.bin",
            rng.normal(size=(10, 4)),
        )
    sequence = KittiSequence(tmp_path, "7")
    # Frame 0 of a KITTI drive is the cam0 origin; its lidar pose is the identity.
    np.testing.assert_allclose(cam[0], np.eye(4), atol=1e-12)
    np.testing.assert_allclose(
        sequence.lidar_poses(), inverse_transform(lidar_poses[0]) @ lidar_poses, atol=1e-9
    )
    assert sequence.read_scan(3).shape == (10, 3)


def test_splits_default_to_kitti_and_presets_use_disjoint_worlds(tmp_path):
    assert read_splits(tmp_path) == {k: list(v) for k, v in KITTI_SPLITS.items()}
    for preset in PRESETS.values():
        seeds = {
            split: {p.world_seed for p in preset.plans if p.split == split}
            for split in ("train", "val", "test")
        }
        assert all(seeds.values())
        assert not (
            seeds["train"] & seeds["val"]
            or seeds["train"] & seeds["test"]
            or seeds["val"] & seeds["test"]
        )
        assert len({p.sequence for p in preset.plans}) == len(preset.plans)
