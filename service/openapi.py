"""OpenAPI additions: POST /register reads its body itself (JSON or multipart), so its two request
schemas and the shared error responses are declared here for the /docs page and for clients."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from pydantic import BaseModel

from service.schemas import ErrorResponse, RegisterJSONRequest, RegisterMultipartRequest

REQUEST_MODELS: tuple[type[BaseModel], ...] = (RegisterJSONRequest, RegisterMultipartRequest)

ERROR_DESCRIPTIONS = {
    400: "Malformed JSON or multipart body.",
    401: "Missing or wrong X-API-Key (only when the service sets UGP_API_KEY).",
    408: "The body did not arrive within UGP_BODY_READ_TIMEOUT_S.",
    413: "Body larger than UGP_MAX_REQUEST_BYTES.",
    415: "Content-Type other than application/json or multipart/form-data.",
    422: (
        "A field is invalid: shape, NaN/inf, point count, file format, identical clouds, "
        "estimator, declared sizes, superpoint count or encoder memory estimate."
    ),
    503: "Not ready yet, or busy (see Retry-After).",
}


def error_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    return {
        status: {"model": ErrorResponse, "description": ERROR_DESCRIPTIONS[status]}
        for status in statuses
    }


def _ref(model: type[BaseModel]) -> dict[str, str]:
    return {"$ref": f"#/components/schemas/{model.__name__}"}


REGISTER_REQUEST_BODY: dict[str, Any] = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {"schema": _ref(RegisterJSONRequest)},
            "multipart/form-data": {
                "schema": _ref(RegisterMultipartRequest),
                "encoding": {
                    "source": {"contentType": "application/octet-stream"},
                    "target": {"contentType": "application/octet-stream"},
                },
            },
        },
    }
}


def install_openapi(app: FastAPI) -> None:
    """Make app.openapi() include the request models referenced by REGISTER_REQUEST_BODY."""

    def build() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = get_openapi(
                title=app.title, version=app.version, description=app.description, routes=app.routes
            )
            components = schema.setdefault("components", {}).setdefault("schemas", {})
            for model in REQUEST_MODELS:
                model_schema = model.model_json_schema(ref_template="#/components/schemas/{model}")
                components.update(model_schema.pop("$defs", {}))
                components[model.__name__] = model_schema
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = build  # type: ignore[method-assign]
