"""Rigid-transform (SE(3)) helpers.

Convention: T is (4, 4) float64 homogeneous ([R t; 0 1]); T maps SOURCE points into the TARGET
frame, target ~= apply_transform(source, T) = source @ R.T + t. Rotations are (3, 3) float64.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def make_transform(rotation: ArrayLike, translation: ArrayLike) -> np.ndarray:
    """rotation (3, 3), translation (3,) -> (4, 4) float64."""
    transform = np.eye(4)
    transform[:3, :3] = np.asarray(rotation, dtype=np.float64).reshape(3, 3)
    transform[:3, 3] = np.asarray(translation, dtype=np.float64).reshape(3)
    return transform


def apply_transform(points: np.ndarray, transform: np.ndarray) -> np.ndarray:
    """points (N, 3) float, transform (4, 4) -> (N, 3) in points' dtype (computed in float64)."""
    points = np.asarray(points)
    transform = np.asarray(transform, dtype=np.float64)
    moved = points.astype(np.float64) @ transform[:3, :3].T + transform[:3, 3]
    return moved.astype(points.dtype, copy=False)


def inverse_transform(transform: np.ndarray) -> np.ndarray:
    """(4, 4) rigid transform -> its inverse (4, 4) float64 (uses R^T, not a general inverse)."""
    transform = np.asarray(transform, dtype=np.float64)
    rotation_t = transform[:3, :3].T
    return make_transform(rotation_t, -rotation_t @ transform[:3, 3])


def rotation_about_z(yaw_rad: float) -> np.ndarray:
    """(3, 3) float64 rotation by yaw_rad (radians, counter-clockwise) about +z."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_from_axis_angle(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rodrigues: axis (3,) (normalised here), angle (radians) -> (3, 3) float64."""
    axis = np.asarray(axis, dtype=np.float64).reshape(3)
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle_rad) * k + (1.0 - np.cos(angle_rad)) * (k @ k)


def transform_from_euler(
    roll_rad: float, pitch_rad: float, yaw_rad: float, translation: ArrayLike = (0.0, 0.0, 0.0)
) -> np.ndarray:
    """(4, 4) float64 with R = Rz(yaw) @ Ry(pitch) @ Rx(roll) (extrinsic x-y-z, vehicle
    convention: roll applied first) and the given translation (3,)."""
    rx = rotation_from_axis_angle(np.array([1.0, 0.0, 0.0]), roll_rad)
    ry = rotation_from_axis_angle(np.array([0.0, 1.0, 0.0]), pitch_rad)
    return make_transform(rotation_about_z(yaw_rad) @ ry @ rx, translation)


def random_rotation(rng: np.random.Generator, max_angle_deg: float | None = None) -> np.ndarray:
    """Random (3, 3) float64 rotation.

    max_angle_deg None: uniform (Haar) on SO(3), from a normalised Gaussian quaternion.
    Otherwise: uniformly random axis, angle uniform in [0, max_angle_deg].
    """
    if max_angle_deg is None:
        w, x, y, z = (q := rng.normal(size=4)) / np.linalg.norm(q)
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
    angle = np.deg2rad(rng.uniform(0.0, max_angle_deg))
    return rotation_from_axis_angle(rng.normal(size=3), angle)


def random_transform(
    rng: np.random.Generator, max_translation: float, max_angle_deg: float | None = None
) -> np.ndarray:
    """(4, 4) float64: random_rotation(rng, max_angle_deg), translation uniform in the cube
    [-max_translation, max_translation]^3."""
    rotation = random_rotation(rng, max_angle_deg)
    return make_transform(rotation, rng.uniform(-max_translation, max_translation, size=3))


def rotation_angle_deg(rotation: np.ndarray) -> float | np.ndarray:
    """Geodesic angle (degrees, in [0, 180]) of rotations: arccos((trace - 1) / 2).
    rotation: (..., 3, 3); returns a float for one matrix, else (...,) float64."""
    rotation = np.asarray(rotation, dtype=np.float64)
    cos_angle = (np.trace(rotation, axis1=-2, axis2=-1) - 1.0) / 2.0
    # Rounding can push the cosine just outside [-1, 1]; arccos would return NaN.
    angle = np.degrees(np.arccos(np.clip(cos_angle, -1.0, 1.0)))
    return float(angle) if angle.ndim == 0 else angle


def is_rotation(rotation: np.ndarray, atol: float = 1e-6) -> bool:
    """True when rotation (3, 3) is orthonormal with determinant +1 (to atol)."""
    rotation = np.asarray(rotation, dtype=np.float64)
    if rotation.shape != (3, 3):
        return False
    orthonormal = np.allclose(rotation.T @ rotation, np.eye(3), atol=atol)
    return bool(orthonormal and abs(np.linalg.det(rotation) - 1.0) <= atol)
