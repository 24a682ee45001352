"""Property-based API test: schemathesis generates requests from /openapi.json for a real uvicorn.

Whatever it sends (valid bodies, fuzzed JSON, random file bytes, odd form fields), the service
answers with a documented status and body, and never with a 5xx. Bounded: a fixed example
budget per operation, derandomized, no deadline. Each test starts its own server and asserts only
on what it sent, so the tests pass alone and in any order.
"""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from helpers.fake_registrar import FakeRegistrar
from helpers.live_service import live_server, metric, metric_values
from service.app import create_app
from service.settings import Settings

MAX_EXAMPLES = 40
# About one generated /register request in six is a valid pair: 100 make missing them all unlikely
# (and derandomized, a given version of the code either always or never does).
REGISTER_EXAMPLES = 100
# Small enough that generated point lists can be valid (and answered 200), not only refused.
FAKE_MIN_POINTS = 3


def fuzzing_server():
    return live_server(
        Settings(max_points=5000, max_request_bytes=1024 * 1024),
        FakeRegistrar(min_points=FAKE_MIN_POINTS),
    )


@pytest.fixture(scope="module")
def server():
    with fuzzing_server() as live:
        yield live


def unhandled_errors(server) -> float:
    return metric(metric_values(server.client.get("/metrics").text), "ugp_unhandled_errors_total")


# The schema is the app's own /openapi.json; it depends on the code, not on the registrar or the
# settings, so it is loaded at collection time (the live server starts later, in the fixture).
schema = schemathesis.openapi.from_dict(create_app(Settings(), FakeRegistrar()).openapi())
FUZZING = dict(deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))


@schema.parametrize()
@settings(max_examples=MAX_EXAMPLES, **FUZZING)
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
    # The catch-all handler (a logged 500 for an unexpected exception) never ran.
    assert unhandled_errors(server) == 0


@pytest.mark.parametrize("media_type", ["application/json", "multipart/form-data"])
def test_generated_register_requests_include_valid_pairs(media_type):
    """The generator reaches the registrar with valid pairs (200), not only refusals."""
    statuses: list[int] = []
    with fuzzing_server() as live:

        @given(case=schema["/register"]["POST"].as_strategy(media_type=media_type))
        @settings(max_examples=REGISTER_EXAMPLES, **FUZZING)
        def send(case):
            statuses.append(case.call(base_url=live.url).status_code)

        send()
        assert unhandled_errors(live) == 0
    assert statuses.count(200) > 0, sorted(set(statuses))
    assert all(status < 500 for status in statuses), sorted(set(statuses))
