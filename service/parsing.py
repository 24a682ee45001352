"""Turn a POST /register request (JSON or multipart) into two point arrays and the parameters.

Both paths end in the same `RegisterJob` with (N, 3) float32 clouds, so JSON and files give the
same answer for the same points. Every problem becomes an `ApiError` naming the field.
CPU-heavy parsing (a 64-beam scan is megabytes of text) runs in a bounded pool of worker
threads (UGP_MAX_CONCURRENT_PARSES), off the event loop. The body is received first, within
UGP_BODY_READ_TIMEOUT_S, and before the request is admitted. Every size is bounded before the
work it bounds: a JSON body's rows are counted before it is decoded, and files declare their
point counts and decoded sizes in headers that the readers check before decoding.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from typing import Any

import anyio.to_thread
import numpy as np
from pydantic import TypeAdapter, ValidationError
from starlette.datastructures import UploadFile
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import Request

from service.body_budget import BodyBudget
from service.errors import ApiError, point_cloud_error, validation_error
from service.schemas import ESTIMATORS, Estimator, RegisterJSONRequest
from service.settings import Settings
from ugp_core.config import DEFAULT_ESTIMATOR
from ugp_core.io import (
    SUPPORTED_FORMATS,
    DeclaredSizeError,
    PointCloudFormatError,
    ReadLimits,
    format_from_name,
    read_points,
)

CLOUD_PARTS = ("source", "target")
FORM_PARAMETERS = ("format", "estimator", "return_correspondences")
MEDIA_TYPES = ("application/json", "multipart/form-data")

_FORMATS_TEXT = ", ".join(SUPPORTED_FORMATS)
_POINTS_TEXT = "a list of [x, y, z] rows of finite numbers"

# What each field accepts, for the "allowed" part of validation errors (longest matching path wins).
ALLOWED_BY_FIELD: dict[str, str] = {
    "": "a JSON object with source, target and optionally estimator, return_correspondences",
    "source": 'an object {"points": [[x, y, z], ...]}',
    "target": 'an object {"points": [[x, y, z], ...]}',
    "source.points": _POINTS_TEXT,
    "target.points": _POINTS_TEXT,
    "estimator": f"one of {', '.join(ESTIMATORS)}",
    "return_correspondences": "true or false",
    "format": f"one of {_FORMATS_TEXT}",
}

_ESTIMATOR = TypeAdapter(Estimator)
_FLAG = TypeAdapter(bool)
_TEXT = TypeAdapter(str)


@dataclass(frozen=True)
class RegisterJob:
    source: np.ndarray  # (N, 3) float32
    target: np.ndarray  # (M, 3) float32
    estimator: str
    return_correspondences: bool
    field_of: dict[
        str, str
    ]  # part -> the field name to report for that cloud ("source.points" or "source")


# The settings behind each reader limit, for the "allowed" part of the 422.
_LIMIT_SETTINGS = {"max_points": "UGP_MAX_POINTS", "max_decoded_bytes": "UGP_MAX_DECODED_MB"}
# Rows of a JSON cloud open with "[": two clouds of max_points rows, each list's own bracket, and
# a few more for strings (estimator) bound the count of a body the schema could accept.
_JSON_BRACKETS_BESIDE_ROWS = 8


async def receive_body(request: Request, timeout_s: float, budget: BodyBudget) -> int:
    """Receive the whole body within ``timeout_s`` (408 beyond), holding its bytes in
    ``budget`` (503 beyond); returns the bytes held, for the caller to give back when the
    request ends.

    Runs before admission, so a client that sends headers and stalls holds no slot, and is cut
    off after the timeout.
    """
    held = 0

    async def receive() -> None:
        nonlocal held
        chunks = []
        async for chunk in request.stream():
            budget.take(len(chunk))
            held += len(chunk)
            chunks.append(chunk)
        # Starlette's own cache of the body: request.body() and request.form() read it from here.
        request._body = b"".join(chunks)

    try:
        await asyncio.wait_for(receive(), timeout=timeout_s)
    except TimeoutError:
        budget.give_back(held)
        raise ApiError(
            408,
            "body",
            f"the request body did not arrive within {timeout_s:g} s",
            f"the whole body within {timeout_s:g} s (UGP_BODY_READ_TIMEOUT_S)",
            headers={"Connection": "close"},
        ) from None
    except BaseException:
        budget.give_back(held)
        raise
    return held


def _settings(request: Request) -> Settings:
    return request.app.state.ugp.settings


async def _in_parse_pool(request: Request, work: Any, *args: Any) -> Any:
    """Run ``work(*args)`` on a worker thread, at most UGP_MAX_CONCURRENT_PARSES at a time."""
    limiter = request.app.state.ugp.parse_limiter
    return await anyio.to_thread.run_sync(work, *args, limiter=limiter)


async def read_register_request(request: Request) -> RegisterJob:
    media_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if media_type == "application/json":
        return await _read_json(request)
    if media_type == "multipart/form-data":
        return await _read_multipart(request)
    raise ApiError(
        415,
        "Content-Type",
        f"unsupported media type {media_type or '(none)'!r}",
        " or ".join(MEDIA_TYPES),
    )


def _as_cloud(rows: list[Any]) -> np.ndarray:
    """(N, 3) float32 from validated [x, y, z] rows; values beyond float32's range become inf
    (refused later)."""
    with np.errstate(over="ignore"):
        return np.asarray(rows, dtype=np.float32).reshape(-1, 3)


def _parse_json(body: bytes) -> RegisterJob:
    try:
        request = RegisterJSONRequest.model_validate_json(body)
    except ValidationError as exc:
        errors = exc.errors(include_url=False)
        status = 400 if errors[0]["type"] == "json_invalid" else 422
        raise validation_error(errors, ALLOWED_BY_FIELD, status) from None
    return RegisterJob(
        source=_as_cloud(request.source.points),
        target=_as_cloud(request.target.points),
        estimator=request.estimator,
        return_correspondences=request.return_correspondences,
        field_of={part: f"{part}.points" for part in CLOUD_PARTS},
    )


def _check_json_rows(body: bytes, max_points: int) -> None:
    """Bound the point count before decoding: every row opens with "[" (a C-speed count), so a
    64 MB body of [0,0,0] rows is refused without building nine million Python lists."""
    brackets = body.count(b"[")
    most = 2 * max_points + _JSON_BRACKETS_BESIDE_ROWS
    if brackets > most:
        raise ApiError(
            422,
            "body",
            f"too many points: the body holds {brackets} '[' (one per point row)",
            f"at most {max_points} points per cloud (UGP_MAX_POINTS), so at most {most} '['",
        )


async def _read_json(request: Request) -> RegisterJob:
    body = await request.body()
    if not body:
        raise ApiError(400, "body", "empty body", ALLOWED_BY_FIELD[""])
    _check_json_rows(body, _settings(request).max_points)
    return await _in_parse_pool(request, _parse_json, body)


def _form_value(adapter: TypeAdapter[Any], value: Any, field: str) -> Any:
    if not isinstance(value, str):
        raise ApiError(
            422, field, "must be a plain form field, not a file", ALLOWED_BY_FIELD[field]
        )
    try:
        return adapter.validate_python(value)
    except ValidationError as exc:
        raise ApiError(
            422, field, exc.errors(include_url=False)[0]["msg"], ALLOWED_BY_FIELD[field]
        ) from None


def _format_of(part: str, upload: UploadFile, format_field: str | None) -> str:
    if format_field is not None:
        return format_field
    if not upload.filename:
        raise ApiError(
            422,
            part,
            "the file has no name to take its format from",
            f"a filename ending in one of {_FORMATS_TEXT}, or the format field",
        )
    try:
        return format_from_name(upload.filename)
    except PointCloudFormatError as exc:
        raise _reader_error(part, exc) from None


def _reader_error(part: str, exc: PointCloudFormatError) -> ApiError:
    """The 422 of a reader's refusal; a declared size beyond a limit also names its setting."""
    error = point_cloud_error(part, exc)
    if isinstance(exc, DeclaredSizeError):
        error = ApiError(
            422, part, error.problem, f"{error.allowed} ({_LIMIT_SETTINGS[exc.limit_name]})"
        )
    return error


def _decode_cloud(
    part: str, data: bytes, format: str, filename: str | None, limits: ReadLimits
) -> np.ndarray:
    try:
        return read_points(data, format=format, name=filename or part, limits=limits)
    except PointCloudFormatError as exc:
        raise _reader_error(part, exc) from None


async def read_form(request: Request, parts: tuple[str, ...], parameters: tuple[str, ...]) -> Any:
    """The multipart form, once every field is one of parts + parameters, each at most once.

    The caller closes it (`await form.close()`). Malformed multipart: 400; an unknown or repeated
    field: 422.
    """
    names = parts + parameters
    try:
        # Counting the clouds among the plain fields too lets a cloud sent as text get its own 422.
        form = await request.form(max_files=len(parts), max_fields=len(names))
    except StarletteHTTPException as exc:  # malformed multipart, too many parts
        raise ApiError(
            400,
            "body",
            f"malformed multipart body: {exc.detail}",
            f"multipart/form-data with files {' and '.join(parts)}",
        ) from None
    try:
        for name in form.keys():
            if name not in names:
                raise ApiError(
                    422,
                    name or "(unnamed form field)",
                    "unknown form field",
                    f"fields {', '.join(names)}",
                )
            if len(form.getlist(name)) > 1:
                raise ApiError(422, name, "given more than once", "each field at most once")
    except BaseException:
        await form.close()
        raise
    return form


def read_format_field(form: Any) -> str | None:
    """The form's `format` field, normalised ("bin", ...); None when absent (each filename's)."""
    if "format" not in form:
        return None
    raw = _form_value(_TEXT, form["format"], "format")
    format_field = raw.lower().lstrip(".")
    if format_field not in SUPPORTED_FORMATS:
        raise ApiError(422, "format", f"unknown format {raw!r}", ALLOWED_BY_FIELD["format"])
    return str(format_field)


async def read_cloud_part(
    request: Request, form: Any, part: str, format_field: str | None
) -> np.ndarray:
    """(N, 3) float32 decoded from the form's file `part` in the parse pool, within the reader
    limits of the settings; 422 naming `part` if missing or bad."""
    upload = form.get(part)
    if not isinstance(upload, UploadFile):
        problem = "missing file" if upload is None else "must be a file part (with a filename)"
        raise ApiError(422, part, problem, f"a {_FORMATS_TEXT} file")
    fmt = _format_of(part, upload, format_field)
    settings = _settings(request)
    limits = ReadLimits(settings.max_points, settings.max_decoded_bytes)
    data = await upload.read()
    return await _in_parse_pool(request, _decode_cloud, part, data, fmt, upload.filename, limits)


async def _read_multipart(request: Request) -> RegisterJob:
    form = await read_form(request, CLOUD_PARTS, FORM_PARAMETERS)
    try:
        format_field = read_format_field(form)
        estimator = (
            _form_value(_ESTIMATOR, form["estimator"], "estimator")
            if "estimator" in form
            else DEFAULT_ESTIMATOR
        )
        flag = form.get("return_correspondences")
        return_correspondences = (
            _form_value(_FLAG, flag, "return_correspondences") if flag is not None else False
        )
        clouds = {
            part: await read_cloud_part(request, form, part, format_field) for part in CLOUD_PARTS
        }
    finally:
        await form.close()
    return RegisterJob(
        source=clouds["source"],
        target=clouds["target"],
        estimator=estimator,
        return_correspondences=return_correspondences,
        field_of={part: part for part in CLOUD_PARTS},
    )
