"""One error shape for every refusal: {"error": {"field", "problem", "allowed"}}.

`ApiError` is raised by the service's own checks; the handlers below turn it, pydantic's request
validation errors, Starlette's HTTP errors (404, 405, malformed multipart) and, last, any
unexpected exception (logged, counted in ugp_unhandled_errors_total, JSON 500) into that shape.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect
from starlette.responses import Response

from ugp_core.io import PointCloudError

# nginx's "client closed request": nobody reads this answer, but the metrics count it apart.
CLIENT_CLOSED_REQUEST = 499

logger = logging.getLogger("ugp.service")


class ApiError(Exception):
    """A refusal with an HTTP status, the offending field, the problem and what is allowed."""

    def __init__(
        self,
        status_code: int,
        field: str,
        problem: str,
        allowed: str,
        headers: Mapping[str, str] | None = None,
    ) -> None:
        super().__init__(f"{status_code} {field}: {problem} (allowed: {allowed})")
        self.status_code = status_code
        self.field = field
        self.problem = problem
        self.allowed = allowed
        self.headers = dict(headers or {})


def point_cloud_error(field: str, exc: PointCloudError) -> ApiError:
    """The 422 of a refusal by ugp_core (a reader or the pipeline), reported against the request's
    field: the service's names ("source", "target.points") replace the library's."""
    return ApiError(422, field, exc.problem or str(exc), exc.allowed or "a usable point cloud")


def error_body(field: str, problem: str, allowed: str) -> dict[str, Any]:
    return {"error": {"field": field, "problem": problem, "allowed": allowed}}


def error_response(error: ApiError) -> JSONResponse:
    return JSONResponse(
        error_body(error.field, error.problem, error.allowed),
        status_code=error.status_code,
        headers=error.headers,
    )


def field_path(loc: Sequence[str | int]) -> str:
    """'source.points.3.0' from pydantic's loc; FastAPI's leading 'body' is dropped."""
    parts = list(loc[1:] if loc and loc[0] == "body" else loc)
    return ".".join(str(part) for part in parts) or "body"


def _allowed_for(error: Mapping[str, Any], allowed_by_field: Mapping[str, str]) -> str:
    ctx = error.get("ctx") or {}
    if "expected" in ctx:
        return str(ctx["expected"])
    # The longest documented prefix of the path, ignoring list indices: 'source.points.3.0' ->
    # 'source.points'.
    names = [str(part) for part in error["loc"] if not isinstance(part, int) and part != "body"]
    while names:
        described = allowed_by_field.get(".".join(names))
        if described is not None:
            return described
        names.pop()
    return allowed_by_field.get("", "see the request schema at /docs")


def validation_error(
    errors: Sequence[Mapping[str, Any]], allowed_by_field: Mapping[str, str], status_code: int = 422
) -> ApiError:
    """The first pydantic error as an ApiError; the count of the others is noted in the problem."""
    first = errors[0]
    problem = str(first["msg"])
    if len(errors) > 1:
        problem += f" (and {len(errors) - 1} more errors)"
    return ApiError(
        status_code, field_path(first["loc"]), problem, _allowed_for(first, allowed_by_field)
    )


def install_error_handlers(app: FastAPI, allowed_by_field: Mapping[str, str]) -> None:
    """Register the handlers; `allowed_by_field` describes what each body field accepts."""

    @app.exception_handler(ApiError)
    async def on_api_error(request: Request, exc: ApiError) -> JSONResponse:
        return error_response(exc)

    @app.exception_handler(RequestValidationError)
    async def on_validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        return error_response(validation_error(exc.errors(), allowed_by_field))

    @app.exception_handler(StarletteHTTPException)
    async def on_http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        allowed = {404: "see /docs for the routes", 405: "see /docs for each route's methods"}
        error = ApiError(
            exc.status_code,
            "path" if exc.status_code in allowed else "body",
            str(exc.detail),
            allowed.get(exc.status_code, "see /docs"),
            headers=exc.headers,
        )
        return error_response(error)

    @app.exception_handler(ClientDisconnect)
    async def on_client_disconnect(request: Request, exc: ClientDisconnect) -> Response:
        # The client left mid-body: not a server fault, so neither a 500 nor an unhandled error.
        logger.info("client disconnected during %s %s", request.method, request.url.path)
        return Response(status_code=CLIENT_CLOSED_REQUEST)

    @app.exception_handler(Exception)
    async def on_unexpected(request: Request, exc: Exception) -> JSONResponse:
        logger.exception("unhandled error on %s %s", request.method, request.url.path)
        request.app.state.metrics.unhandled_errors.inc()
        return JSONResponse(
            error_body("service", "internal error", "retry later; the error is logged"),
            status_code=500,
        )
