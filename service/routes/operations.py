"""Health, readiness, model metadata and metrics."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Response
from fastapi.responses import JSONResponse
from prometheus_client import CONTENT_TYPE_LATEST

from service.auth import require_api_key
from service.dependencies import State, get_registrar
from service.errors import error_body
from service.openapi import error_responses
from service.registration import model_info
from service.schemas import ErrorResponse, HealthResponse, ModelResponse, ReadyResponse
from ugp_core.pipeline.interfaces import ServableRegistrar
from ugp_core.pipeline.model_metadata import json_safe

public = APIRouter()
protected = APIRouter(dependencies=[Depends(require_api_key)])


@public.get(
    "/healthz",
    response_model=HealthResponse,
    summary="The process is up",
    responses={
        503: {
            "model": ErrorResponse,
            "description": "The model failed to load: restart the process.",
        }
    },
)
def healthz(state: State) -> Any:
    if state.failed:
        return JSONResponse(
            error_body("service", state.detail, "restart with a valid UGP_MODEL_PATH"),
            status_code=503,
        )
    return HealthResponse(status="ok")


@public.get(
    "/readyz",
    response_model=ReadyResponse,
    summary="Model loaded and warmed up",
    responses={503: {"model": ReadyResponse, "description": "Still loading, or loading failed."}},
)
def readyz(state: State) -> Any:
    body = ReadyResponse(ready=state.ready, detail=state.detail)
    return body if state.ready else JSONResponse(body.model_dump(), status_code=503)


@protected.get(
    "/v1/model",
    response_model=ModelResponse,
    summary="Model metadata",
    responses=error_responses(401, 503),
)
def model(
    state: State, registrar: Annotated[ServableRegistrar, Depends(get_registrar)]
) -> ModelResponse:
    info = model_info(registrar.metadata)
    return ModelResponse(
        name=info.name,
        version=info.version,
        min_points=registrar.min_points,
        max_points=state.settings.max_points,
        metadata=json_safe(registrar.metadata),
    )


@protected.get(
    "/metrics",
    summary="Prometheus metrics",
    response_class=Response,
    responses={
        200: {"content": {CONTENT_TYPE_LATEST: {}}, "description": "Prometheus text format."},
        **error_responses(401),
    },
)
def metrics(state: State) -> Response:
    return Response(state.metrics.exposition(), media_type=CONTENT_TYPE_LATEST)
