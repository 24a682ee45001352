"""The training data stream: augmented pairs keep an exact ground truth, yaw covers the full
circle, and the stream is a deterministic function of (seed, iteration)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from helpers.train_dataset import PAIR_DISTANCE, tiny_config, write_tiny_dataset
from ugp_core.data import AugmentConfig
from ugp_core.geometry import apply_transform, rotation_angle_deg
from ugp_core.train import open_split_pairs
from ugp_core.train.pair_order import pair_index_at
from ugp_core.train.samples import TrainingSteps

pytestmark = pytest.mark.torch

SEED = 7
# The tiny world is sampled on a 0.8 m grid and thinned per scan; with the right transform most
# stage-0 points of the source lie on a target point (up to voxel averaging and 1 cm noise).
ALIGNED_RESIDUAL_M = 0.15
MIN_ALIGNED_SHARE = 0.4  # ~0.6 measured (keep 0.7 x overlap); a stale GT gives ~0.01


@pytest.fixture(scope="module")
def pairs(tmp_path_factory):
    root = write_tiny_dataset(tmp_path_factory.mktemp("tiny") / "data")
    return open_split_pairs(root, "train", PAIR_DISTANCE)


@pytest.fixture(scope="module")
def steps(pairs):
    return TrainingSteps(pairs, tiny_config(), AugmentConfig(), SEED)


def aligned_share(source: np.ndarray, target: np.ndarray, transform: np.ndarray) -> float:
    """Share of source points (N, 3) within ALIGNED_RESIDUAL_M of a target point under transform."""
    residuals, _ = cKDTree(target).query(apply_transform(source.astype(np.float64), transform))
    return float(np.mean(residuals < ALIGNED_RESIDUAL_M))


@settings(max_examples=12, deadline=None, derandomize=True)
@given(iteration=st.integers(0, 10**6))
def test_augmented_ground_truth_still_aligns_the_clouds(steps, iteration):
    batch = steps[iteration].batch
    source, target = batch.src.points[0].numpy(), batch.tgt.points[0].numpy()
    transform = batch.transform.numpy().astype(np.float64)
    assert aligned_share(source, target, transform) > MIN_ALIGNED_SHARE
    # The supervision was built from the same (augmented) transform: overlapping patches exist
    # and the sampled patch pairs contain ground-truth point pairs.
    assert len(batch.node_corr_indices) > 0
    assert bool(batch.fine_point_matches.any())


def test_stale_ground_truth_would_be_caught(pairs, steps):
    """The residual check can fail: the un-augmented transform no longer aligns the clouds."""
    iteration = next(i for i in range(50) if _augmentation_angle(pairs, steps, i) > 30.0)
    step = steps[iteration]
    raw = pairs[step.pair_index].transform
    share = aligned_share(step.batch.src.points[0].numpy(), step.batch.tgt.points[0].numpy(), raw)
    assert share < 0.2


def _augmentation_angle(pairs, steps, iteration) -> float:
    """Rotation (deg) the augmentation added to the ground truth of `iteration`'s pair."""
    pair_index = pair_index_at(iteration, len(pairs), steps.seed)
    augmented = steps[iteration].batch.transform.numpy().astype(np.float64)[:3, :3]
    return rotation_angle_deg(augmented @ pairs[pair_index].transform[:3, :3].T)


def test_yaw_augmentation_covers_the_full_circle(pairs, steps):
    angles = np.array([_augmentation_angle(pairs, steps, i) for i in range(24)])
    # Uniform yaw on the circle gives a geodesic angle uniform on [0, 180] (plus the small tilt).
    assert angles.max() > 150.0 and np.median(angles) > 45.0


def test_stream_is_a_function_of_seed_and_iteration(pairs, steps):
    again = TrainingSteps(pairs, tiny_config(), AugmentConfig(), SEED)
    a, b = steps[5].batch, again[5].batch
    assert torch.equal(a.transform, b.transform) and torch.equal(a.src.points[0], b.src.points[0])
    assert not torch.equal(steps[6].batch.transform, a.transform)
    # Each epoch visits every pair exactly once.
    epoch = [pair_index_at(i, len(pairs), SEED) for i in range(len(pairs))]
    assert sorted(epoch) == list(range(len(pairs)))
