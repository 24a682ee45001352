"""Memory a refused request leaves behind (issue 15): its arrays go when the refusal is answered.

The slow test runs a real `ugp serve` process (bundled model, default settings) and sends it a JSON
pair of UGP_MAX_POINTS points per cloud spread so widely that the encoder's memory estimate refuses
it, after both clouds were decoded and preprocessed: the most memory a JSON request can make the
service allocate and then give up. Its RSS must come back to within 300 MB of idle (the issue's
bar); it is skipped outside CI when the bundled model ugp_core/assets/ugp_compact.onnx is absent.
"""

from __future__ import annotations

import json
import time
import weakref

import numpy as np
import psutil
import pytest

from helpers.ci_guard import skip_outside_ci
from helpers.live_service import json_body, served_process
from service.errors import ApiError
from service.limiter import InferenceLimiter
from service.monitoring import ServiceMetrics
from service.settings import Settings
from ugp_core.assets import bundled_model_path
from ugp_core.pipeline.cache import EncodingCache
from ugp_core.pipeline.errors import InvalidPointCloud

MB = 1_000_000
AFTER_BAR_BYTES = 300 * MB  # the bar: RSS after a request within 300 MB of idle
SETTLE_S = 10.0  # the release runs after the answer is sent; give it time on a loaded box


def _widest_json_pair(num_points: int) -> bytes:
    """A JSON body of two num_points clouds filling a 100 x 100 x 8 m box: ~920 superpoints
    each, beyond the default encoder memory bound (refused only after preprocessing)."""
    rng = np.random.default_rng(5)
    cloud = np.round(rng.uniform((-50, -50, 0), (50, 50, 8), size=(num_points, 3)), 2)
    return json.dumps(json_body(cloud, cloud + 0.5)).encode()


def _settled_rss(process: psutil.Process, most: int) -> int:
    """The process's RSS once it is at most `most`, or after SETTLE_S (whichever first)."""
    deadline = time.monotonic() + SETTLE_S
    rss = process.memory_info().rss
    while rss > most and time.monotonic() < deadline:
        time.sleep(0.2)
        rss = process.memory_info().rss
    return rss


def test_a_refusal_raised_from_the_encoders_error_holds_none_of_its_arrays():
    """The service answers an encoder refusal with an ApiError raised `from None` while handling
    it; the encoder's frames (its preprocessed clouds) must go although the error is still held."""
    limiter = InferenceLimiter(1, 0, 1.0, ServiceMetrics(EncodingCache(0).stats))
    arrays: list[weakref.ref[np.ndarray]] = []

    def encode() -> None:
        pyramid = np.zeros(1000)  # stands for a refused cloud's preprocessed pyramid
        arrays.append(weakref.ref(pyramid))
        raise InvalidPointCloud.build("points", "too many superpoints", "fewer")

    def job() -> None:
        try:
            encode()
        except InvalidPointCloud:
            raise ApiError(422, "points", "cannot be encoded", "fewer") from None

    try:
        error = limiter.beside(job).exception()
    finally:
        limiter.close()
    assert isinstance(error, ApiError) and isinstance(error.__context__, InvalidPointCloud)
    assert arrays[0]() is None, "the encoder's array outlived its frames"


@pytest.mark.slow  # one request preprocessing two 500k-point clouds: about 25 s on 2 shared cores
def test_refused_json_pair_at_max_points_leaves_rss_near_idle():
    if not bundled_model_path().exists():
        skip_outside_ci(f"needs the committed model {bundled_model_path()}")
    body = _widest_json_pair(Settings().max_points)
    with served_process() as served:
        process = psutil.Process(served.process.pid)
        idle = process.memory_info().rss
        answer = served.client.post(
            "/register", content=body, headers={"content-type": "application/json"}
        )
        after = _settled_rss(process, idle + AFTER_BAR_BYTES)
    assert answer.status_code == 422, answer.text
    assert "encoder memory" in answer.json()["error"]["problem"]
    assert after - idle < AFTER_BAR_BYTES, (idle / MB, after / MB)
