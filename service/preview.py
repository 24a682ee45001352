"""POST /v1/preview: one scan file decoded by the service's readers, decimated for display.

The web page decodes KITTI .bin and .npy itself; PCD, PLY and LAS/LAZ come here instead, so the
page never needs a second implementation of those readers. The scan passes the same checks as a
/register cloud (formats, UGP_MAX_REQUEST_BYTES, UGP_MAX_POINTS, the model's min_points, finite
coordinates within 1e5 m), with the same error bodies; it runs no inference, so it takes no slot
of the inference pool.
"""

from __future__ import annotations

import numpy as np
from starlette.requests import Request
from starlette.responses import JSONResponse

from service.errors import ApiError
from service.limits import check_cloud
from service.parsing import read_cloud_part, read_form, read_format_field

CLOUD_PART = "cloud"
# Enough for a scan's shape in the page's 3D view; a 64-beam scan (~120k points) shows every 2nd.
DISPLAY_LIMIT = 60_000
MILLIMETRE_DECIMALS = 3


def decimate(points: np.ndarray, limit: int) -> np.ndarray:
    """(N, 3) -> (min(N, about limit), 3): every k-th row, k = ceil(N / limit), so the scan's
    spatial spread survives (a scan is ordered by beam and azimuth)."""
    step = -(-len(points) // limit)
    return points[::step]


async def read_preview(request: Request, min_points: int, max_points: int) -> JSONResponse:
    """A service.schemas.PreviewResponse body for the request's file part `cloud`, or ApiError."""
    media_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if media_type != "multipart/form-data":
        raise ApiError(
            415,
            "Content-Type",
            f"unsupported media type {media_type or '(none)'!r}",
            "multipart/form-data",
        )
    form = await read_form(request, (CLOUD_PART,), ("format",))
    try:
        points = await read_cloud_part(request, form, CLOUD_PART, read_format_field(form))
    finally:
        await form.close()
    check_cloud(points, CLOUD_PART, min_points, max_points)
    shown = np.round(decimate(points, DISPLAY_LIMIT).astype(np.float64), MILLIMETRE_DECIMALS)
    # JSON built directly: the rows were checked above, and re-validating 60k of them through the
    # response model would cost more than reading the file.
    return JSONResponse(
        {"points": shown.tolist(), "num_points": len(points), "display_limit": DISPLAY_LIMIT}
    )
