"""Checks shared by every reader (decoded coordinates) and writer (caller-given arrays)."""

from __future__ import annotations

import numpy as np

from ugp_core.io.errors import PointCloudFormatError

# Writers accept x, y, z and optionally a fourth intensity column.
WRITABLE_COLUMNS = (3, 4)


def float32_nonfinite_rows(array: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """array: (N, C) real numbers -> (C-contiguous (N, C) float32 copy, (K,) int64 indices of its
    rows holding NaN/inf). The float32 conversion comes first so that float64 values beyond the
    float32 range count as inf instead of being passed on; the callers report those rows."""
    with np.errstate(over="ignore"):
        converted = np.ascontiguousarray(array, dtype=np.float32)
    return converted, np.flatnonzero(~np.isfinite(converted).all(axis=1))


def finalize_xyz(xyz: np.ndarray, source: str) -> np.ndarray:
    """Validate decoded coordinates and return them as a contiguous ``(N, 3) float32`` array.

    xyz: (N, 3) of any numeric dtype. The float32 conversion happens before the finiteness
    check so float64 values beyond the float32 range are reported as inf rather than passed on.
    """
    if xyz.shape[0] == 0:
        raise PointCloudFormatError.build(
            source, "the file contains zero points", "at least one point"
        )
    points, bad_rows = float32_nonfinite_rows(xyz)
    if bad_rows.size:
        raise PointCloudFormatError.build(
            source,
            f"{bad_rows.size} of {points.shape[0]} rows have NaN/inf coordinates "
            f"(first bad row index {bad_rows[0]})",
            "finite x, y, z in every row",
        )
    return points


def writable_points(points: np.ndarray) -> np.ndarray:
    """Validate an array given to a writer; return it as a contiguous ``(N, C) float32`` array.

    points: (N, 3) x, y, z or (N, 4) x, y, z, intensity; any real numeric dtype; N >= 1; finite.
    Anything a writer emits must be readable again, so writers refuse what readers refuse.
    Raises ValueError (the array is the caller's, not a malformed file).
    """
    array = np.asarray(points)
    if array.ndim != 2 or array.shape[1] not in WRITABLE_COLUMNS:
        raise ValueError(f"points must have shape (N, 3) or (N, 4), got {array.shape}")
    if array.dtype.kind not in "iuf":
        raise ValueError(f"points must have a real numeric dtype, got {array.dtype}")
    if array.shape[0] == 0:
        raise ValueError("points must contain at least one point, got zero rows")
    result, bad_rows = float32_nonfinite_rows(array)
    if bad_rows.size:
        raise ValueError(
            f"points has {bad_rows.size} rows with NaN/inf (first bad row index {bad_rows[0]}); "
            "expected finite values"
        )
    return result
