"""Input checks applied before any preprocessing: shape, dtype, finiteness, point count."""

from __future__ import annotations

import numpy as np

from ugp_core.io.coordinates import float32_nonfinite_rows
from ugp_core.pipeline.errors import InvalidPointCloud


def validate_points(points: object, field: str, min_points: int) -> np.ndarray:
    """Check a caller-given cloud and return it as a C-contiguous (N, 3) float32 array.

    points: array-like (N, 3) of real numbers, N >= min_points, all finite (after the float32
    conversion, so float64 values beyond float32 range count as inf).
    Raises InvalidPointCloud naming `field` (e.g. "source", "target", "points").
    """
    try:
        array = np.asarray(points)
    except (TypeError, ValueError) as exc:  # ragged nested lists
        raise InvalidPointCloud.build(
            field, f"not an array ({exc})", "an (N, 3) array of numbers"
        ) from exc
    if array.dtype == object or not (
        np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)
    ):
        raise InvalidPointCloud.build(
            field, f"dtype {array.dtype} is not a real number type", "float or int coordinates"
        )
    if array.ndim != 2 or array.shape[1] != 3:
        raise InvalidPointCloud.build(
            field, f"shape {array.shape}", "(N, 3): one x, y, z row per point"
        )
    if array.shape[0] < min_points:
        raise InvalidPointCloud.build(
            field, f"too few points: {array.shape[0]}", f"at least {min_points} points"
        )
    array, bad_rows = float32_nonfinite_rows(array)
    if bad_rows.size:
        raise InvalidPointCloud.build(
            field,
            f"{bad_rows.size} of {array.shape[0]} rows have NaN/inf coordinates (first bad row "
            f"{bad_rows[0]})",
            "finite x, y, z within float32 range in every row",
        )
    return array
