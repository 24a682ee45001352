"""Weighted Kabsch: exact recovery, weighting, reflection handling, degenerate weights."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from ugp_core.matching import segment_weighted_kabsch, weighted_kabsch

SETTINGS = settings(derandomize=True, max_examples=60, deadline=None)


def random_transform(rng: np.random.Generator, max_translation: float = 50.0) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    transform[:3, 3] = rng.uniform(-max_translation, max_translation, 3)
    return transform


def apply(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ transform[:3, :3].T + transform[:3, 3]


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 200))
def test_recovers_random_se3(seed, n):
    rng = np.random.default_rng(seed)
    transform = random_transform(rng)
    src = rng.uniform(-30.0, 30.0, (n, 3))
    weights = rng.uniform(0.05, 1.0, n)
    estimate = weighted_kabsch(src, apply(transform, src), weights)
    assert estimate.dtype == np.float64 and estimate.shape == (4, 4)
    np.testing.assert_allclose(estimate, transform, atol=1e-5)
    assert np.isclose(np.linalg.det(estimate[:3, :3]), 1.0)


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), batch=st.integers(1, 8), n=st.integers(3, 50))
def test_batched_equals_per_item(seed, batch, n):
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(batch, n, 3)) * 10.0
    tgt = rng.normal(size=(batch, n, 3)) * 10.0  # arbitrary (non-rigid) data: least-squares fits
    weights = rng.uniform(0.0, 1.0, (batch, n))
    batched = weighted_kabsch(src, tgt, weights)
    assert batched.shape == (batch, 4, 4)
    for b in range(batch):
        np.testing.assert_allclose(
            batched[b], weighted_kabsch(src[b], tgt[b], weights[b]), atol=1e-9
        )


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1))
def test_weights_select_the_subset(seed):
    """Zero-weight points must not influence the fit: half the data follows another transform."""
    rng = np.random.default_rng(seed)
    good, bad = random_transform(rng), random_transform(rng)
    src = rng.uniform(-20.0, 20.0, (40, 3))
    tgt = np.concatenate([apply(good, src[:20]), apply(bad, src[20:])])
    weights = np.r_[rng.uniform(0.1, 1.0, 20), np.zeros(20)]
    np.testing.assert_allclose(weighted_kabsch(src, tgt, weights), good, atol=1e-6)


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1))
def test_least_squares_optimality_and_no_reflection(seed):
    """On mirrored data the best proper rotation is returned (det +1), and no perturbation of it
    lowers the weighted squared error."""
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(30, 3)) * np.array([10.0, 5.0, 1.0])
    tgt = src * np.array([1.0, 1.0, -1.0])  # a reflection: no rotation maps src onto tgt
    weights = rng.uniform(0.1, 1.0, 30)
    estimate = weighted_kabsch(src, tgt, weights)
    assert np.isclose(np.linalg.det(estimate[:3, :3]), 1.0)

    def cost(transform):
        return float((weights * np.square(apply(transform, src) - tgt).sum(axis=1)).sum())

    best = cost(estimate)
    for _ in range(20):
        perturbed = estimate.copy()
        perturbed[:3, :3] = (
            Rotation.from_rotvec(rng.normal(size=3) * 0.02).as_matrix() @ estimate[:3, :3]
        )
        perturbed[:3, 3] += rng.normal(size=3) * 0.02
        assert cost(perturbed) >= best - 1e-9


def test_empty_or_zero_weights_give_identity():
    rng = np.random.default_rng(0)
    src, tgt = rng.normal(size=(10, 3)), rng.normal(size=(10, 3))
    np.testing.assert_array_equal(weighted_kabsch(src, tgt, np.zeros(10)), np.eye(4))
    np.testing.assert_array_equal(weighted_kabsch(np.zeros((0, 3)), np.zeros((0, 3))), np.eye(4))
    batched = weighted_kabsch(
        np.stack([src, src]), np.stack([tgt, tgt]), np.stack([np.zeros(10), np.ones(10)])
    )
    np.testing.assert_array_equal(batched[0], np.eye(4))
    assert not np.allclose(batched[1], np.eye(4))


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), num_segments=st.integers(1, 12))
def test_segment_kabsch_equals_per_segment_fit(seed, num_segments):
    rng = np.random.default_rng(seed)
    num_corr = int(rng.integers(1, 200))
    src = rng.uniform(-40.0, 40.0, (num_corr, 3))
    tgt = rng.uniform(-40.0, 40.0, (num_corr, 3))
    weights = rng.uniform(0.0, 1.0, num_corr)
    segments = rng.integers(0, num_segments, num_corr)  # unsorted, some segments may be empty
    result = segment_weighted_kabsch(src, tgt, weights, segments, num_segments)
    assert result.shape == (num_segments, 4, 4)
    for s in range(num_segments):
        members = segments == s
        if members.sum() == 0:
            np.testing.assert_array_equal(result[s], np.eye(4))
        elif members.sum() >= 3:  # below 3 points the rotation is not unique
            expected = weighted_kabsch(src[members], tgt[members], weights[members])
            np.testing.assert_allclose(result[s], expected, atol=1e-8)
