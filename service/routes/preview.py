"""POST /v1/preview (the web page's display points for formats it does not decode itself)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Request
from fastapi.responses import JSONResponse

from service.auth import require_api_key
from service.dependencies import State, get_registrar
from service.openapi import error_responses
from service.preview import DISPLAY_LIMIT, read_preview
from service.schemas import PreviewMultipartRequest, PreviewResponse
from ugp_core.pipeline.interfaces import ServableRegistrar

router = APIRouter(dependencies=[Depends(require_api_key)])

PREVIEW_REQUEST_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "multipart/form-data": {
                "schema": PreviewMultipartRequest.model_json_schema(),
                "encoding": {"cloud": {"contentType": "application/octet-stream"}},
            }
        },
    }
}


@router.post(
    "/v1/preview",
    response_model=PreviewResponse,
    summary="Decode one scan for display",
    description=f"Send one scan file (part `cloud`) and get at most {DISPLAY_LIMIT} of its points, "
    "evenly spread, for a 3D view. The file passes the same checks, with the same errors, as a "
    "/register cloud.",
    responses=error_responses(400, 401, 413, 415, 422, 503),
    openapi_extra=PREVIEW_REQUEST_BODY,
)
async def preview(
    request: Request, state: State, registrar: Annotated[ServableRegistrar, Depends(get_registrar)]
) -> JSONResponse:
    return await read_preview(request, registrar.min_points, state.settings.max_points)
