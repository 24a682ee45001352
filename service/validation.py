"""Checks on the decoded clouds that the schema cannot express: sizes, finiteness, identical
pair."""

from __future__ import annotations

import numpy as np

from service.errors import ApiError
from service.schemas import MAX_ABS_COORDINATE_M


def check_cloud(points: np.ndarray, field: str, min_points: int, max_points: int) -> None:
    """Raise ApiError(422) naming `field` unless points is a usable (N, 3) cloud.

    points: (N, 3) float32, min_points <= N <= max_points,
    every |coordinate| <= MAX_ABS_COORDINATE_M.
    """
    if points.ndim != 2 or points.shape[1] != 3:
        raise ApiError(422, field, f"wrong shape {tuple(points.shape)}", "(N, 3) rows of x, y, z")
    count = points.shape[0]
    if count == 0:
        raise ApiError(422, field, "empty cloud", f"at least {min_points} points")
    if count > max_points:
        raise ApiError(
            422, field, f"too many points: {count}", f"at most {max_points} points (UGP_MAX_POINTS)"
        )
    finite_rows = np.isfinite(points).all(axis=1)
    if not finite_rows.all():
        first = int(np.flatnonzero(~finite_rows)[0])
        raise ApiError(
            422,
            field,
            f"non-finite coordinate (NaN or inf, or beyond float32 range) in row {first}",
            "finite numbers within float32 range",
        )
    far_rows = (np.abs(points) > MAX_ABS_COORDINATE_M).any(axis=1)
    if far_rows.any():
        first = int(np.flatnonzero(far_rows)[0])
        raise ApiError(
            422,
            field,
            f"coordinate beyond {MAX_ABS_COORDINATE_M:g} m in row {first}",
            f"|x|, |y|, |z| <= {MAX_ABS_COORDINATE_M:g} m: a local frame (subtract the map origin)",
        )
    if count < min_points:
        raise ApiError(422, field, f"too few points: {count}", f"at least {min_points} points")


def check_distinct(source_key: str, target_key: str, target_field: str) -> None:
    """Identical clouds carry no information about a motion: refuse them instead of answering
    identity."""
    if source_key == target_key:
        raise ApiError(422, target_field, "identical to source", "two different scans")
