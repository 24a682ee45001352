"""SE(3) helpers: inverse, composition, rotation sampling."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ugp_core.geometry import (
    apply_transform,
    inverse_transform,
    is_rotation,
    make_transform,
    random_rotation,
    random_transform,
    rotation_about_z,
    rotation_angle_deg,
    rotation_from_axis_angle,
    transform_from_euler,
)

SETTINGS = settings(derandomize=True, max_examples=50, deadline=None)
seeds = st.integers(0, 2**31)


@SETTINGS
@given(seed=seeds)
def test_random_rotations_are_orthonormal_with_det_one(seed):
    rng = np.random.default_rng(seed)
    for rotation in (random_rotation(rng), random_rotation(rng, 30.0)):
        np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
        assert np.linalg.det(rotation) == pytest.approx(1.0, abs=1e-12)
        assert is_rotation(rotation)


@SETTINGS
@given(seed=seeds, max_angle=st.floats(0.0, 180.0))
def test_bounded_rotation_respects_max_angle(seed, max_angle):
    rotation = random_rotation(np.random.default_rng(seed), max_angle)
    assert rotation_angle_deg(rotation) <= max_angle + 1e-6


@SETTINGS
@given(seed=seeds)
def test_inverse_and_composition(seed):
    rng = np.random.default_rng(seed)
    a, b = random_transform(rng, 50.0), random_transform(rng, 50.0)
    np.testing.assert_allclose(inverse_transform(a) @ a, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(a @ inverse_transform(a), np.eye(4), atol=1e-12)
    points = rng.normal(scale=20.0, size=(50, 3))
    np.testing.assert_allclose(
        apply_transform(apply_transform(points, a), b), apply_transform(points, b @ a), atol=1e-9
    )
    np.testing.assert_allclose(
        apply_transform(apply_transform(points, a), inverse_transform(a)), points, atol=1e-9
    )
    assert np.all(np.abs(a[:3, 3]) <= 50.0)


@SETTINGS
@given(seed=seeds, angle=st.floats(0.0, 179.0))
def test_axis_angle_and_yaw_have_their_angle(seed, angle):
    axis = np.random.default_rng(seed).normal(size=3)
    assert rotation_angle_deg(rotation_from_axis_angle(axis, np.deg2rad(angle))) == pytest.approx(
        angle, abs=1e-5
    )
    assert rotation_angle_deg(rotation_about_z(np.deg2rad(angle))) == pytest.approx(angle, abs=1e-5)


def test_euler_order_and_translation():
    yaw_only = transform_from_euler(0.0, 0.0, 0.7, (1.0, 2.0, 3.0))
    np.testing.assert_allclose(yaw_only, make_transform(rotation_about_z(0.7), [1, 2, 3]))
    # R = Rz @ Ry @ Rx: roll acts first, so x stays on the x-z plane after a roll.
    T = transform_from_euler(0.3, 0.2, 0.1)
    expected = (
        rotation_about_z(0.1)
        @ rotation_from_axis_angle([0, 1, 0], 0.2)
        @ rotation_from_axis_angle([1, 0, 0], 0.3)
    )
    np.testing.assert_allclose(T[:3, :3], expected)
    assert is_rotation(T[:3, :3])


def test_apply_transform_keeps_dtype_and_maps_source_to_target():
    points = np.array([[1.0, 0.0, 0.0]], dtype=np.float32)
    T = make_transform(rotation_about_z(np.pi / 2), [0.0, 0.0, 5.0])
    moved = apply_transform(points, T)
    assert moved.dtype == np.float32
    np.testing.assert_allclose(moved, [[0.0, 1.0, 5.0]], atol=1e-6)


def test_is_rotation_rejects_reflections_and_scaling():
    assert not is_rotation(np.diag([1.0, 1.0, -1.0]))
    assert not is_rotation(2.0 * np.eye(3))
