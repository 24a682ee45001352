"""FastAPI dependencies: the service state, and the Registrar once it is ready."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from service.errors import ApiError
from service.lifecycle import ServiceState
from service.registration import RegistrationService
from ugp_core.pipeline.interfaces import ServableRegistrar

# A model load plus warm-up takes seconds; ask clients to come back after about that long.
NOT_READY_RETRY_AFTER_S = 5


def get_state(request: Request) -> ServiceState:
    return request.app.state.ugp


State = Annotated[ServiceState, Depends(get_state)]


def get_registrar(state: State) -> ServableRegistrar:
    if not state.ready or state.registrar is None:
        raise ApiError(
            503,
            "service",
            f"not ready: {state.detail}",
            "retry once GET /readyz answers ready",
            headers={"Retry-After": str(NOT_READY_RETRY_AFTER_S)},
        )
    return state.registrar


def get_registration_service(
    state: State, registrar: Annotated[ServableRegistrar, Depends(get_registrar)]
) -> RegistrationService:
    assert state.limiter is not None  # created by the lifespan, before any request
    return RegistrationService(
        registrar, state.cache, state.limiter, state.metrics, state.settings.max_points
    )
