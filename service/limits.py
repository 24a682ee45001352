"""The service's own limits on decoded clouds; the pipeline's checks (shape, dtype, finiteness,
minimum count) are ugp_core.pipeline.validation's, reported with the request's field names."""

from __future__ import annotations

import numpy as np

from service.errors import ApiError, point_cloud_error
from service.schemas import MAX_ABS_COORDINATE_M
from ugp_core.pipeline.errors import InvalidPointCloud
from ugp_core.pipeline.validation import validate_points


def check_cloud(points: np.ndarray, field: str, min_points: int, max_points: int) -> None:
    """Raise ApiError(422) naming `field` unless points (decoded, (N, 3) float32) is usable.

    Service limits: N <= max_points (checked first: it is the cheapest) and every |coordinate| <=
    MAX_ABS_COORDINATE_M; then the pipeline's own checks with min_points.
    """
    count = points.shape[0] if points.ndim else 0
    if count > max_points:
        raise ApiError(
            422, field, f"too many points: {count}", f"at most {max_points} points (UGP_MAX_POINTS)"
        )
    try:
        validate_points(points, field, min_points)
    except InvalidPointCloud as exc:
        raise point_cloud_error(field, exc) from None
    far_rows = (np.abs(points) > MAX_ABS_COORDINATE_M).any(axis=1)
    if far_rows.any():
        first = int(np.flatnonzero(far_rows)[0])
        raise ApiError(
            422,
            field,
            f"coordinate beyond {MAX_ABS_COORDINATE_M:g} m in row {first}",
            f"|x|, |y|, |z| <= {MAX_ABS_COORDINATE_M:g} m: a local frame (subtract the map origin)",
        )


def check_distinct(source_key: str, target_key: str, target_field: str) -> None:
    """Identical clouds carry no information about a motion: refuse them instead of answering
    identity."""
    if source_key == target_key:
        raise ApiError(422, target_field, "identical to source", "two different scans")
