"""Property-based API test: schemathesis generates requests from /openapi.json against a real uvicorn.

Whatever it sends (valid bodies, fuzzed JSON, random file bytes, odd form fields), the service
answers with a documented status and body, and never with a 5xx. Bounded: a fixed example
budget per operation, derandomized, no deadline.
"""

from __future__ import annotations

import pytest
import schemathesis
from fake_registrar import FakeRegistrar
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)
from test_service_support import live_server, metric, metric_values

from service.app import create_app
from service.settings import Settings

MAX_EXAMPLES = 40
# Small enough that generated point lists can be valid (and answered 200), not only refused.
FAKE_MIN_POINTS = 3


@pytest.fixture(scope="module")
def server():
    with live_server(
        Settings(max_points=5000, max_request_bytes=1024 * 1024),
        FakeRegistrar(min_points=FAKE_MIN_POINTS),
    ) as live:
        yield live


# The schema is the app's own /openapi.json; it depends on the code, not on the registrar or the
# settings, so it is loaded at collection time (the live server starts later, in the fixture).
schema = schemathesis.openapi.from_dict(create_app(Settings(), FakeRegistrar()).openapi())


@schema.parametrize()
@settings(
    max_examples=MAX_EXAMPLES,
    deadline=None,
    derandomize=True,
    suppress_health_check=list(HealthCheck),
)
def test_generated_requests_get_documented_answers_and_no_5xx(case, server):
    case.call_and_validate(
        base_url=server.url,
        checks=[
            not_a_server_error,
            status_code_conformance,
            content_type_conformance,
            response_schema_conformance,
        ],
    )


def test_the_run_never_reached_the_catch_all_handler(server):
    values = metric_values(server.client.get("/metrics").text)
    assert metric(values, "ugp_unhandled_errors_total") == 0
    # The run reached the registrar with valid pairs, not only refusals.
    assert (
        metric(values, "ugp_http_requests_total", route="/register", method="POST", status="200")
        > 0
    )
