"""Optional API key: when UGP_API_KEY is set, protected routes require header X-API-Key."""

from __future__ import annotations

import secrets
from typing import Annotated

from fastapi import Request, Security
from fastapi.security import APIKeyHeader

from service import API_KEY_HEADER
from service.errors import ApiError

api_key_header = APIKeyHeader(
    name=API_KEY_HEADER,
    auto_error=False,
    description=(
        "Required on every route but /healthz and /readyz when the service sets UGP_API_KEY."
    ),
)


async def require_api_key(
    request: Request, given: Annotated[str | None, Security(api_key_header)]
) -> None:
    expected = request.app.state.ugp.settings.api_key
    if expected is None:
        return
    challenge = {"WWW-Authenticate": "ApiKey"}
    allowed = f"the service's key in header {API_KEY_HEADER}"
    if not given:
        raise ApiError(401, API_KEY_HEADER, "missing API key", allowed, headers=challenge)
    # Constant-time comparison: response timing must not reveal how much of a guess was right.
    if not secrets.compare_digest(given.encode(), expected.get_secret_value().encode()):
        raise ApiError(401, API_KEY_HEADER, "wrong API key", allowed, headers=challenge)
