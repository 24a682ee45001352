"""Memory of the heaviest JSON requests (issue 15): peak RSS stays under 2 GB and RSS returns
near idle after each.

The slow tests run a real `ugp serve` process (bundled model, default settings) and send it one
request of REQUESTS: pairs of UGP_MAX_POINTS points per cloud that the encoder's memory estimate
refuses after both clouds were decoded and preprocessed (one spread so wide it forms ~920
superpoints, one a dense volume of only ~650 superpoints whose pyramid stages are the cost), and
a pair under 1 MiB that the encoder runs. Peak RSS must stay under 2 GB and RSS come back to
within 300 MB of idle (the issue's bars); they are skipped
outside CI when the bundled model ugp_core/assets/ugp_compact.onnx is absent. The fast test checks
the mechanism behind the first: a refusal's chained traceback holds none of the encoder's arrays.
"""

from __future__ import annotations

import json
import threading
import time
import weakref
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import psutil
import pytest

from helpers.ci_guard import skip_outside_ci
from helpers.live_service import json_body, served_process
from service.errors import ApiError
from service.limiter import InferenceLimiter
from service.memory import IdleRelease
from service.monitoring import ServiceMetrics
from service.settings import Settings
from ugp_core.assets import bundled_model_path
from ugp_core.pipeline.cache import EncodingCache
from ugp_core.pipeline.errors import InvalidPointCloud

MB = 1_000_000
AFTER_BAR_BYTES = 300 * MB  # the bar: RSS after a request within 300 MB of idle
PEAK_BAR_BYTES = 2000 * MB  # the bar: peak RSS under the worst request of each kind
ANSWER_BAR_S = 120.0  # a refusal comes after decoding and preprocessing; ~30 s on 2 loaded cores
SETTLE_S = 10.0  # the release runs after the answer is sent; give it time on a loaded box


def _uniform_json_pair(num_points: int, half_width_m: float) -> bytes:
    """A JSON body of two num_points clouds filling a (2 half_width_m)^2 x 8 m box."""
    rng = np.random.default_rng(5)
    low, high = (-half_width_m, -half_width_m, 0.0), (half_width_m, half_width_m, 8.0)
    cloud = np.round(rng.uniform(low, high, size=(num_points, 3)), 2)
    return json.dumps(json_body(cloud, cloud + 0.5)).encode()


# Request -> (body, status, a phrase of the answer).
REQUESTS = {
    # UGP_MAX_POINTS per cloud over 100 x 100 m: ~920 superpoints each, beyond the default encoder
    # memory bound, so refused only after both clouds were decoded and preprocessed.
    "refused_at_max_points": (
        lambda: _uniform_json_pair(Settings().max_points, 50.0),
        422,
        "encoder memory",
    ),
    # UGP_MAX_POINTS per cloud over 84 x 84 x 8 m: ~650 superpoints each, under every superpoint
    # bound, but 303k stage-0 and 199k stage-1 points each (1.6 GB measured for one encoder run):
    # refused by the estimate's point terms, which name the input grid to coarsen.
    "dense_volume_at_max_points": (
        lambda: _uniform_json_pair(Settings().max_points, 42.0),
        422,
        "voxelise the cloud coarser than",
    ),
    # 20k points over 84 x 84 m: ~650 superpoints each, encoded in full, from a 0.85 MB body
    # (under the 1 MiB after which the middleware marks the idle release dirty).
    "encoded_from_a_small_body": (lambda: _uniform_json_pair(20_000, 42.0), 200, "transform"),
}


@contextmanager
def _peak_rss(process: psutil.Process) -> Iterator[list[int]]:
    """Yield a one-element list that holds the process's highest RSS sampled (every 20 ms)
    while the block ran, once it has."""
    peak = [process.memory_info().rss]
    done = threading.Event()

    def sample() -> None:
        while not done.wait(0.02):
            peak[0] = max(peak[0], process.memory_info().rss)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    try:
        yield peak
    finally:
        done.set()
        sampler.join()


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
    limiter = InferenceLimiter(1, 0, 1.0, ServiceMetrics(EncodingCache(0).stats), IdleRelease(0.0))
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


@pytest.mark.slow  # two decode and preprocess two 500k-point clouds each: ~30 s on 2 cores
@pytest.mark.parametrize("request_name", sorted(REQUESTS))
def test_rss_peaks_under_2_gb_and_returns_near_idle_after_the_heaviest_json_requests(
    request_name,
):
    if not bundled_model_path().exists():
        skip_outside_ci(f"needs the committed model {bundled_model_path()}")
    make_body, status, phrase = REQUESTS[request_name]
    body = make_body()
    with served_process() as served:
        process = psutil.Process(served.process.pid)
        idle = process.memory_info().rss
        with _peak_rss(process) as peak:
            start = time.monotonic()
            answer = served.client.post(
                "/register", content=body, headers={"content-type": "application/json"}
            )
            seconds = time.monotonic() - start
        after = _settled_rss(process, idle + AFTER_BAR_BYTES)
    assert answer.status_code == status, answer.text
    assert phrase in answer.text
    assert peak[0] < PEAK_BAR_BYTES, (idle / MB, peak[0] / MB)
    assert seconds < ANSWER_BAR_S
    assert after - idle < AFTER_BAR_BYTES, (idle / MB, after / MB)
