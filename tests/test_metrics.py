"""Registration metrics against hand computations."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from ugp_core.metrics import (
    inlier_ratio,
    is_registered,
    mean_registration_recall,
    patch_inlier_ratio,
    registration_errors,
    relative_rotation_error,
    relative_translation_error,
    summarize_registrations,
)


def test_rre_of_known_rotations():
    rz3 = Rotation.from_euler("z", 3.0, degrees=True).as_matrix()
    assert relative_rotation_error(rz3, np.eye(3)) == pytest.approx(3.0, abs=1e-9)
    assert relative_rotation_error(np.eye(3), np.eye(3)) == 0.0
    # 180 deg: the cosine may round past -1; clipping keeps it finite.
    assert relative_rotation_error(np.diag([1.0, -1.0, -1.0]), np.eye(3)) == pytest.approx(180.0)


@settings(derandomize=True, max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), angle=st.floats(0.0, 179.0))
def test_rre_is_the_angle_of_the_relative_rotation(seed, angle):
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    delta = Rotation.from_rotvec(axis / np.linalg.norm(axis) * math.radians(angle)).as_matrix()
    r_gt = Rotation.random(random_state=rng).as_matrix()
    assert relative_rotation_error(r_gt @ delta, r_gt) == pytest.approx(angle, abs=1e-5)
    assert relative_rotation_error(delta @ r_gt, r_gt) == pytest.approx(angle, abs=1e-5)


def test_rte_and_batched_errors():
    assert relative_translation_error([3.0, 4.0, 0.0], [0.0, 0.0, 0.0]) == pytest.approx(5.0)
    est, gt = np.tile(np.eye(4), (2, 1, 1)), np.tile(np.eye(4), (2, 1, 1))
    est[1, :3, :3] = Rotation.from_euler("x", 10.0, degrees=True).as_matrix()
    est[1, :3, 3] = [1.0, 2.0, 2.0]
    rre, rte = registration_errors(est, gt)
    np.testing.assert_allclose(rre, [0.0, 10.0], atol=1e-9)
    np.testing.assert_allclose(rte, [0.0, 3.0])


def test_registration_recall_thresholds_are_strict():
    assert is_registered(4.99, 1.99) and not is_registered(5.0, 1.0) and not is_registered(1.0, 2.0)
    np.testing.assert_array_equal(
        is_registered(np.array([1.0, 6.0]), np.array([0.5, 0.5])), [True, False]
    )


def test_summary_by_hand():
    rre = np.array([1.0, 2.0, 10.0, 3.0])
    rte = np.array([0.1, 0.3, 0.2, 5.0])  # pairs 3 (rotation) and 4 (translation) fail
    summary = summarize_registrations(rre, rte)
    assert summary["RR"] == pytest.approx(0.5)
    assert summary["RRE"] == pytest.approx(1.5) and summary["RTE"] == pytest.approx(0.2)
    assert summary["RRE*"] == pytest.approx(4.0) and summary["RTE*"] == pytest.approx(1.4)
    assert summary["num_pairs"] == 4 and summary["num_registered"] == 2
    failed = summarize_registrations([30.0], [10.0])
    assert failed["RR"] == 0.0 and math.isnan(failed["RRE"]) and failed["RRE*"] == 30.0
    with pytest.raises(ValueError):
        summarize_registrations([], [])


def test_mean_registration_recall():
    assert mean_registration_recall({10: 0.998, 20: 0.993, 30: 0.968, 40: 0.82}) == pytest.approx(
        0.94475
    )
    with pytest.raises(ValueError):
        mean_registration_recall({})


def test_inlier_ratio_by_hand():
    transform = np.eye(4)
    transform[:3, 3] = [10.0, 0.0, 0.0]
    src = np.zeros((4, 3))
    tgt = np.array(
        [[10.0, 0, 0], [10.5, 0, 0], [11.0, 0, 0], [13.0, 0, 0]]
    )  # residuals 0, .5, 1, 3
    assert inlier_ratio(src, tgt, transform) == pytest.approx(0.5)  # 1.0 is not < 1.0
    assert inlier_ratio(src, tgt, transform, threshold=1.5) == pytest.approx(0.75)
    assert inlier_ratio(np.zeros((0, 3)), np.zeros((0, 3)), transform) == 0.0


def test_patch_inlier_ratio_by_hand():
    transform = np.eye(4)
    transform[:3, :3] = Rotation.from_euler("z", 90.0, degrees=True).as_matrix()
    src = np.zeros((3, 2, 3))
    src[:, 0] = [1.0, 0.0, 0.0]  # maps to (0, 1, 0)
    src[:, 1] = [5.0, 5.0, 5.0]
    tgt = np.full((3, 2, 3), 50.0)
    tgt[0, 1] = [0.0, 1.5, 0.0]  # 0.5 m away: match 0 is an inlier patch pair
    tgt[1, 0] = [0.0, 1.7, 0.0]  # 0.7 m away: no
    tgt[2, 0] = [0.0, 1.1, 0.0]  # 0.1 m away but masked out: no
    src_masks = np.ones((3, 2), bool)
    tgt_masks = np.array([[True, True], [True, True], [False, True]])
    assert patch_inlier_ratio(src, tgt, src_masks, tgt_masks, transform) == pytest.approx(1 / 3)
    assert patch_inlier_ratio(
        src, tgt, src_masks, tgt_masks, transform, threshold=0.8
    ) == pytest.approx(2 / 3)
    assert patch_inlier_ratio(src[:0], tgt[:0], src_masks[:0], tgt_masks[:0], transform) == 0.0


@settings(derandomize=True, max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_patch_inlier_ratio_equals_naive_loop(seed):
    """Blocks of patch pairs (more than one block here) give the naive per-pair answer."""
    rng = np.random.default_rng(seed)
    batch = 150
    src = rng.uniform(-3, 3, (batch, 5, 3))
    tgt = rng.uniform(-3, 3, (batch, 4, 3))
    src_masks, tgt_masks = rng.random((batch, 5)) > 0.3, rng.random((batch, 4)) > 0.3
    transform = np.eye(4)
    expected = np.mean(
        [
            any(
                src_masks[b, i] and tgt_masks[b, j] and np.linalg.norm(src[b, i] - tgt[b, j]) < 1.0
                for i in range(5)
                for j in range(4)
            )
            for b in range(batch)
        ]
    )
    assert patch_inlier_ratio(
        src, tgt, src_masks, tgt_masks, transform, threshold=1.0
    ) == pytest.approx(expected)
