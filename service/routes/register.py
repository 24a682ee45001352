"""POST /register."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Request

from service.auth import require_api_key
from service.dependencies import State, get_registration_service
from service.openapi import REGISTER_REQUEST_BODY, error_responses
from service.parsing import receive_body
from service.registration import RegistrationService
from service.schemas import RegisterResponse

router = APIRouter(dependencies=[Depends(require_api_key)])


@router.post(
    "/register",
    response_model=RegisterResponse,
    summary="Register two scans",
    description="Send two scans (JSON points or files) and get the rigid transform that maps the "
    "source scan into the target's frame, with a calibrated confidence.",
    responses=error_responses(400, 401, 408, 413, 415, 422, 503),
    openapi_extra=REGISTER_REQUEST_BODY,
)
async def register(
    request: Request,
    state: State,
    service: Annotated[RegistrationService, Depends(get_registration_service)],
) -> RegisterResponse:
    # The whole body first, then admission: stalled uploads never hold an inference slot.
    assert state.body_budget is not None  # created by the lifespan, before any request
    held = await receive_body(request, state.settings.body_read_timeout_s, state.body_budget)
    try:
        return await service.register(request)
    finally:
        state.body_budget.give_back(held)
