"""The service with the real Registrar and the bundled ONNX model over HTTP, on simulated 64-beam
pairs.

Skipped outside CI when the bundled model ugp_core/assets/ugp_compact.onnx is absent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from helpers.ci_guard import require_module, skip_outside_ci
from helpers.live_service import json_body, live_server, metric, metric_values
from service.settings import Settings
from ugp_core.assets import bundled_model_path
from ugp_core.metrics import is_registered, relative_rotation_error, relative_translation_error

# Real encodes of 64-beam pairs: tens of seconds on 2 cores.
pytestmark = pytest.mark.slow

MODEL_PATH = bundled_model_path()
NUM_PAIRS = 3
PAIR_DISTANCE_M = 10.0

if not MODEL_PATH.exists():
    skip_outside_ci(f"needs the committed model {MODEL_PATH}")


@dataclass(frozen=True)
class SimulatedPair:
    source_bin: bytes  # KITTI .bin bytes
    target_bin: bytes
    transform: np.ndarray  # (4, 4) float64 ground truth, target ~= T @ source


@pytest.fixture(scope="module")
def pairs() -> list[SimulatedPair]:
    """NUM_PAIRS 64-beam pairs ~10 m apart from one simulated urban drive (open3d ray casting)."""
    require_module("open3d")
    from ugp_core.data import make_pair_indices, relative_transform
    from ugp_core.data.sequence import SimulatedDrive, SimulationSpec

    drive = SimulatedDrive(
        SimulationSpec(style="urban", sensor="hdl64", num_frames=NUM_PAIRS * 30, seed=3)
    )
    indices = make_pair_indices(drive.poses, PAIR_DISTANCE_M)[:NUM_PAIRS]
    assert len(indices) == NUM_PAIRS
    return [
        SimulatedPair(
            drive.scan(i).xyzi().astype(np.float32).tobytes(),
            drive.scan(j).xyzi().astype(np.float32).tobytes(),
            relative_transform(drive.poses[i], drive.poses[j]),
        )
        for i, j in indices
    ]


@pytest.fixture(scope="module")
def registrar():
    from ugp_core.pipeline import Registrar

    return Registrar(model_path=MODEL_PATH)


def xyz(kitti_bytes: bytes) -> np.ndarray:
    return np.frombuffer(kitti_bytes, dtype=np.float32).reshape(-1, 4)[:, :3]


def bin_parts(pair) -> dict:
    return {
        "source": ("source.bin", pair.source_bin, "application/octet-stream"),
        "target": ("target.bin", pair.target_bin, "application/octet-stream"),
    }


def assert_registered(body: dict, truth: np.ndarray) -> None:
    """The answer is within the RR thresholds (RRE < 5 deg, RTE < 2 m) and carries a confidence."""
    transform = np.asarray(body["transform"])
    rre = relative_rotation_error(transform[:3, :3], truth[:3, :3])
    rte = relative_translation_error(transform[:3, 3], truth[:3, 3])
    assert 0.0 <= body["confidence"] <= 1.0
    assert is_registered(rre, rte), f"off by RRE {rre:.2f} deg, RTE {rte:.2f} m (ok={body['ok']})"


def test_real_pairs_are_registered_and_json_equals_multipart(pairs, registrar):
    # No cache: the JSON request must re-encode, so equality proves both parsers give the same
    # points.
    with live_server(Settings(cache_memory_mb=0), registrar) as server:
        for pair in pairs:
            as_files = server.client.post("/register", files=bin_parts(pair))
            assert as_files.status_code == 200, as_files.text
            assert_registered(as_files.json(), pair.transform)
            as_json = server.client.post(
                "/register", json=json_body(xyz(pair.source_bin), xyz(pair.target_bin))
            )
            assert as_json.status_code == 200, as_json.text
            np.testing.assert_allclose(
                as_json.json()["transform"], as_files.json()["transform"], atol=1e-6
            )
        model = server.client.get("/v1/model").json()
        assert (model["name"], model["version"]) == (registrar.model_name, registrar.model_version)
        assert model["min_points"] == registrar.min_points


def test_answer_holds_every_field_of_the_cli_result(pairs, registrar):
    pair = pairs[0]
    registration = registrar.match(
        registrar.encode(xyz(pair.source_bin)), registrar.encode(xyz(pair.target_bin))
    )
    with live_server(Settings(), registrar) as server:
        body = server.client.post("/register", files=bin_parts(pair)).json()
    assert set(registration.to_dict()) <= set(body)
    np.testing.assert_allclose(body["transform"], registration.transform, atol=1e-6)


def test_a_scan_shared_by_two_pairs_is_encoded_once(pairs, registrar):
    first, second = pairs[0], pairs[1]
    with live_server(Settings(), registrar) as server:
        before = metric(
            metric_values(server.client.get("/metrics").text), "ugp_encoding_cache_misses_total"
        )
        a = server.client.post("/register", files=bin_parts(first)).json()
        chained = {
            **bin_parts(second),
            "source": ("source.bin", first.source_bin, "application/octet-stream"),
        }
        b = server.client.post("/register", files=chained).json()
        values = metric_values(server.client.get("/metrics").text)
    assert a["cache"] == {"source_hit": False, "target_hit": False}
    assert b["cache"] == {"source_hit": True, "target_hit": False}
    assert metric(values, "ugp_encoding_cache_misses_total") - before == 3


def test_a_lattice_of_too_many_superpoints_gets_422_not_gigabytes(pairs, registrar):
    """A hostile 67 KB request: a 12^3 lattice of points 5 m apart as JSON. It forms 1728
    superpoints; the answer names the field and the limit, and the server keeps serving."""
    axis = np.arange(12) * 5.0
    lattice = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    with live_server(Settings(), registrar) as server:
        refused = server.client.post("/register", json=json_body(lattice, xyz(pairs[0].target_bin)))
        assert refused.status_code == 422, refused.text
        error = refused.json()["error"]
        assert error["field"] == "source.points" and "1728 superpoints" in error["problem"]
        assert "at most 1024 superpoints" in error["allowed"]
        assert server.client.post("/register", files=bin_parts(pairs[0])).status_code == 200
