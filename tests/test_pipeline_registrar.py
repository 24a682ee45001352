"""ugp_core.pipeline.Registrar on a random-init (seeded) compact export: agreement with the torch
path, encode/match caching, Encoding serialisation, input validation, result fields.

A random-init model says nothing about accuracy (that needs the trained model); what must hold
is that the onnxruntime pipeline computes what the torch model + the same numpy matching compute.
"""

from __future__ import annotations

import dataclasses
import json
import pickle
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from export.sample_clouds import synthetic_scan_sample
from helpers.random_compact import random_compact_model, shared_export
from helpers.result_fields import RESULT_KEYS
from ugp_core.geometry import apply_transform, inverse_transform, make_transform, rotation_about_z
from ugp_core.matching.refinement import TargetIndex
from ugp_core.model import register_pair_torch_detailed
from ugp_core.pipeline import Encoding, InvalidPointCloud, Registrar, Registration
from ugp_core.pipeline.encoding import TARGET_INDEX_BYTES_PER_POINT
from ugp_core.preprocess import preprocess_cloud

pytestmark = pytest.mark.torch

SCENE = 21
TRANSFORM = make_transform(rotation_about_z(np.deg2rad(20.0)), np.array([3.0, -2.0, 0.2]))


@pytest.fixture(scope="module")
def model():
    return random_compact_model()


@pytest.fixture(scope="module")
def model_path(model, tmp_path_factory):
    return shared_export(model, tmp_path_factory)


@pytest.fixture(scope="module")
def registrar(model_path):
    # Without the fallback chain: the torch path has one estimator, and a random model's answers
    # are rarely ok, so the chain would answer with another (tests/test_pipeline_fallback.py).
    return Registrar(model_path, num_threads=1, fallback=None)


@pytest.fixture(scope="module")
def pair():
    """(source, target): one scene sampled at two azimuth resolutions, the source moved so that
    target ~= TRANSFORM @ source."""
    target = synthetic_scan_sample(SCENE, 420)
    source = apply_transform(
        synthetic_scan_sample(SCENE, 330), inverse_transform(TRANSFORM)
    ).astype(np.float32)
    return source, target


@pytest.fixture(scope="module")
def registration(registrar, pair):
    """Without refinement: the torch path (the paper's network and estimators) has none."""
    return registrar.register(*pair, return_correspondences=True, refine=False)


def test_onnx_pipeline_agrees_with_the_torch_path(model, registration, pair):
    reference = register_pair_torch_detailed(model, *pair)
    assert registration.num_correspondences > 0
    assert abs(registration.num_correspondences - len(reference.correspondences)) <= 0.02 * len(
        reference.correspondences
    )
    np.testing.assert_allclose(registration.transform, reference.transform, rtol=0, atol=1e-3)


def test_superpoint_matches_are_the_coarse_matches_of_the_torch_path(model, registration, pair):
    reference = register_pair_torch_detailed(model, *pair)
    matches = registration.superpoint_matches
    assert matches.dtype == np.int64 and matches.shape == reference.superpoint_pairs.shape
    shared = {tuple(m) for m in matches.tolist()} & {
        tuple(m) for m in reference.superpoint_pairs.tolist()
    }
    assert len(shared) >= 0.98 * len(matches)  # near-ties at the top-k cut-off may swap


def test_superpoint_matches_only_when_correspondences_are_asked_for(registrar, pair):
    source, target = (registrar.encode(points) for points in pair)
    plain = registrar.match(source, target)
    assert plain.correspondences is None and plain.superpoint_matches is None


def test_matching_cached_encodings_reproduces_register(registrar, registration, pair):
    source, target = (registrar.encode(points) for points in pair)
    restored = [Encoding.from_bytes(e.to_bytes()) for e in (source, target)]
    for encodings in ((source, target), restored):
        result = registrar.match(*encodings, refine=False)
        np.testing.assert_array_equal(result.transform, registration.transform)
        assert (result.inliers, result.confidence) == (
            registration.inliers,
            registration.confidence,
        )
        assert set(result.timings_ms) == {"match", "estimate", "refine"}


def test_register_builds_the_targets_index_before_matching_and_answers_as_match(
    registrar, pair, monkeypatch
):
    built: list[int] = []
    build = TargetIndex.build

    def counted(cls, points):
        built.append(len(points))
        return build(points)

    monkeypatch.setattr(TargetIndex, "build", classmethod(counted))
    registered = registrar.register(*pair)
    assert len(built) == 1  # the target's, before its encode; the match reused it
    source, target = (registrar.encode(points) for points in pair)
    matched = registrar.match(source, target)
    assert len(built) == 2  # a plain encoding builds its index on first use
    np.testing.assert_array_equal(registered.transform, matched.transform)
    assert (registered.inliers, registered.confidence) == (matched.inliers, matched.confidence)


def test_registration_fields(registrar, registration):
    assert registration.transform.shape == (4, 4) and registration.transform.dtype == np.float64
    rotation = registration.transform[:3, :3]
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-9)
    assert 0.0 <= registration.confidence <= 1.0
    threshold = registrar.confidence_model(registration.estimator).threshold
    assert registration.ok == (registration.confidence >= threshold)
    assert 0 <= registration.inliers <= registration.num_correspondences
    timings = registration.timings_ms
    assert set(timings) == {"read", "preprocess", "encode", "match", "estimate", "refine", "total"}
    # The two clouds are prepared on two threads: their stages overlap but never exceed twice
    # the wall time; match and estimate run after both, one at a time.
    per_cloud = timings["read"] + timings["preprocess"] + timings["encode"]
    assert 0 < per_cloud <= 2 * timings["total"]
    assert 0 < timings["match"] + timings["estimate"] + timings["refine"] <= timings["total"]
    assert registration.correspondences.shape == (registration.num_correspondences, 6)
    assert registration.correspondences.dtype == np.float32


def test_to_dict_is_the_json_result_object(registration):
    result = json.loads(json.dumps(registration.to_dict()))
    assert set(result) == RESULT_KEYS
    np.testing.assert_array_equal(np.array(result["transform"]), registration.transform)
    with_pairs = registration.to_dict(include_correspondences=True)
    assert set(with_pairs) == RESULT_KEYS | {"correspondences"}
    assert np.array(with_pairs["correspondences"]).shape == (registration.num_correspondences, 6)


def test_ransac_estimator(registrar, pair):
    result = registrar.register(*pair, estimator="ransac")
    assert isinstance(result, Registration) and result.estimator == "ransac"
    rotation = result.transform[:3, :3]
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(rotation) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="estimator"):
        registrar.register(*pair, estimator="icp")


def test_encoding_round_trip_and_size(registrar, pair):
    encoding = registrar.encode(pair[0])
    restored = Encoding.from_bytes(encoding.to_bytes())
    for name in Encoding.__dataclass_fields__:
        original, copy = getattr(encoding, name), getattr(restored, name)
        assert copy.dtype == original.dtype
        np.testing.assert_array_equal(copy, original)
    arrays = sum(getattr(encoding, n).nbytes for n in Encoding.__dataclass_fields__)
    index_bound = TARGET_INDEX_BYTES_PER_POINT * len(encoding.fine_points)
    assert restored.nbytes == encoding.nbytes == arrays + index_bound
    assert len(encoding.to_bytes()) < 1.01 * arrays + 4096  # uncompressed npz + headers


def test_encoding_from_bytes_rejects_foreign_data(registrar, pair):
    import io

    encoding = registrar.encode(pair[0])
    with pytest.raises(ValueError):
        Encoding.from_bytes(b"not an npz archive")
    buffer = io.BytesIO()
    np.savez(buffer, format=np.array("other-format-v9"), superpoints=encoding.superpoints)
    with pytest.raises(ValueError, match="format"):
        Encoding.from_bytes(buffer.getvalue())
    buffer = io.BytesIO()
    np.savez(buffer, format=np.array("ugp-encoding-v1"), superpoints=encoding.superpoints)
    with pytest.raises(ValueError, match="arrays"):
        Encoding.from_bytes(buffer.getvalue())
    buffer = io.BytesIO()  # an object array needs pickle, which from_bytes never allows
    np.savez(
        buffer, format=np.array("ugp-encoding-v1"), superpoints=np.array([{"x": 1}], dtype=object)
    )
    with pytest.raises(ValueError):
        Encoding.from_bytes(buffer.getvalue())


def _nan_row(points):
    bad = points.copy()
    bad[17, 1] = np.nan
    return bad


@pytest.mark.parametrize(
    ("make_bad", "problem"),
    [
        (_nan_row, "NaN/inf"),
        (lambda p: p[:, :2], "shape"),
        (lambda p: p[:, :, None], "shape"),
        (lambda p: p[:3], "too few points: 3"),
        (lambda p: p.astype(str), "dtype"),
        (lambda p: np.full_like(p, 1e39, dtype=np.float64), "NaN/inf"),  # beyond float32 range
        (
            lambda p: (p[:500] % 0.5).astype(np.float32),
            "coarse voxels",
        ),  # 0.5 m cube: one superpoint
    ],
)
def test_bad_input_raises_invalid_point_cloud_naming_the_field(registrar, pair, make_bad, problem):
    source, target = pair
    with pytest.raises(InvalidPointCloud) as info:
        registrar.register(source, make_bad(target))
    error = info.value
    assert isinstance(error, ValueError)
    assert error.field == "target" and problem in error.problem and error.allowed
    assert str(error).startswith("target: ")
    copy = pickle.loads(pickle.dumps(error))  # crosses worker-process boundaries intact
    assert (copy.field, copy.problem, copy.allowed) == (error.field, error.problem, error.allowed)


def test_a_refused_source_is_reported_once_the_target_work_has_ended(registrar, pair, monkeypatch):
    source, target = pair
    ended = []
    encode = registrar._encode

    def slow_target(points, field, timings, as_target=False):
        try:
            if field == "target":
                time.sleep(0.3)  # the source is refused long before this ends
            return encode(points, field, timings, as_target)
        finally:
            ended.append(field)

    monkeypatch.setattr(registrar, "_encode", slow_target)
    with pytest.raises(InvalidPointCloud) as info:
        registrar.register(source[:3], target)
    assert info.value.field == "source" and ended == ["source", "target"]


def test_min_points_wide_apart_is_enough_to_encode(registrar):
    spacing = 3 * registrar.config.preprocess.pyramid.voxel(4)
    points = np.array(
        [[i * spacing, (i % 2) * spacing, 0.0] for i in range(registrar.min_points)], np.float32
    )
    encoding = registrar.encode(points)
    assert encoding.superpoints.shape[0] == registrar.min_points
    with pytest.raises(InvalidPointCloud, match="points"):
        registrar.encode(points[:-1])


def test_model_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="ugp export"):
        Registrar(tmp_path / "missing.onnx")
    import onnx
    from onnx import TensorProto, helper

    graph = helper.make_graph(
        [helper.make_node("Identity", ["x"], ["y"])],
        "plain",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])],
    )
    onnx.save(
        helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]),
        tmp_path / "plain.onnx",
    )
    with pytest.raises(ValueError, match="not a UGP encoder export"):
        Registrar(tmp_path / "plain.onnx")


def test_pipeline_imports_no_torch(model_path, pair, tmp_path):
    np.save(tmp_path / "source.npy", pair[0])
    np.save(tmp_path / "target.npy", pair[1])
    script = (
        "import sys\n"
        "from ugp_core.pipeline import Registrar\n"
        f"result = Registrar({str(model_path)!r}, "
        f"num_threads=1).register({str(tmp_path / 'source.npy')!r}, "
        f"{str(tmp_path / 'target.npy')!r})\n"
        "assert result.timings_ms['read'] > 0\n"
        "print(sorted(m for m in sys.modules if m == 'torch' or m.startswith('torch.')))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "[]"


def _lattice(per_side: int, spacing_m: float = 5.0) -> np.ndarray:
    """(per_side**3, 3) float32 points on a cubic lattice: every point its own coarse voxel."""
    axis = np.arange(per_side) * spacing_m
    return (
        np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3).astype(np.float32)
    )


def test_too_many_superpoints_are_refused_before_the_encoder(model_path, monkeypatch):
    """A 12^3 lattice 5 m apart (1728 points, 67 KB as JSON) forms 1728 superpoints; encoding it
    would take gigabytes (M x M embeddings), so it is refused, naming the limit, before encoding."""
    registrar = Registrar(model_path, num_threads=1)
    calls = []
    monkeypatch.setattr(registrar._encoder, "run", lambda inputs: calls.append(inputs))
    with pytest.raises(InvalidPointCloud) as info:
        registrar.encode(_lattice(12), field="source")
    error = info.value
    assert error.field == "source" and "1728 superpoints" in error.problem
    assert f"at most {registrar.max_superpoints} superpoints" in error.allowed and calls == []
    small = Registrar(model_path, num_threads=1, max_superpoints=100)
    with pytest.raises(InvalidPointCloud, match="at most 100 superpoints"):
        small.encode(_lattice(5))  # 125 superpoints
    assert small.encode(_lattice(4)).superpoints.shape[0] == 64


def test_refinement_is_kept_only_when_it_verifies(registrar, registration, pair):
    """The refined answer's overlap fitness is never below the global estimate's, and the
    unrefined answer reports the global estimate's own fitness."""
    source, target = (registrar.encode(points) for points in pair)
    refined = registrar.match(source, target)
    assert 0.0 <= registration.fitness <= 1.0 and not registration.refined
    assert 0.0 <= registration.translation_conditioning <= 1.0  # measured unrefined too
    assert refined.fitness >= registration.fitness
    if refined.refined:
        assert 0.0 <= refined.translation_conditioning <= 1.0
    else:
        np.testing.assert_array_equal(refined.transform, registration.transform)


def test_encoder_memory_estimate_is_checked_before_the_encoder(model_path, monkeypatch):
    """A cloud whose estimated encoder memory (grows with superpoints^2) passes the bound is
    refused before the encoder runs, naming the bound and the superpoints it admits."""
    registrar = Registrar(model_path, num_threads=1, max_encoder_memory_bytes=64 * 2**20)
    calls = []
    monkeypatch.setattr(registrar._encoder, "run", lambda inputs: calls.append(inputs))
    with pytest.raises(InvalidPointCloud) as info:
        registrar.encode(_lattice(7), field="target")  # 343 superpoints: about 170 MiB
    assert info.value.field == "target" and "343 superpoints" in info.value.problem
    assert "at most 64 MiB (about 172 superpoints)" in info.value.allowed and calls == []
    assert registrar.max_encodable_superpoints() == 172  # isqrt((64 - 30) MiB / 1200 bytes)


def _dense_volume(num_points: int) -> np.ndarray:
    """num_points uniform over 84 x 84 x 8 m: ~650 superpoints however many points."""
    rng = np.random.default_rng(5)
    return rng.uniform((-42.0, -42.0, 0.0), (42.0, 42.0, 8.0), (num_points, 3)).astype(np.float32)


def test_encoder_memory_estimate_grows_with_the_pyramids_neighbours_not_only_superpoints(
    registrar,
):
    """Denser volumes of the same extent form the same superpoints yet estimate more (their
    fine stages dominate: the bundled model measured 539 / 600 / 925 MiB for 20k / 50k / 100k
    points, bench/bench_encoder_memory.py); the sample scans stay under the default bound."""
    from service.settings import Settings
    from ugp_core.assets import sample_pair
    from ugp_core.io import read_points
    from ugp_core.pipeline.onnx_encoder import encoder_memory_estimate

    config = registrar.config.preprocess
    dense = [preprocess_cloud(_dense_volume(n), config) for n in (20_000, 50_000, 100_000)]
    assert len({inputs.superpoints.shape[0] for inputs in dense}) == 1
    estimates = [encoder_memory_estimate(inputs) for inputs in dense]
    assert estimates == sorted(estimates) and estimates[2] > 2 * estimates[0]
    default_bytes = Settings().max_encoder_memory_mb * 2**20
    pair = sample_pair()
    for path in (pair.source, pair.target):
        scan = preprocess_cloud(read_points(path), config)
        assert encoder_memory_estimate(scan) < 0.7 * default_bytes
    assert estimates[2] > default_bytes


def test_a_dense_volume_is_refused_naming_its_points_and_how_to_thin_it(model_path, monkeypatch):
    """100k points over 84 x 84 x 8 m form only ~650 superpoints, under every superpoint bound,
    but their stage-0 neighbours alone need over a GB: refused before the encoder, and the
    answer says which stage and what helps."""
    registrar = Registrar(model_path, num_threads=1, max_encoder_memory_bytes=768 * 2**20)
    monkeypatch.setattr(registrar._encoder, "run", lambda inputs: pytest.fail("encoder ran"))
    with pytest.raises(InvalidPointCloud) as info:
        registrar.encode(_dense_volume(100_000), field="source")
    assert info.value.field == "source"
    assert "stage-0 points" in info.value.problem and "MiB of encoder memory" in info.value.problem
    allowed = "at most 768 MiB (voxelise the cloud coarser than 0.3 m, or crop it)"
    assert info.value.allowed == allowed


def test_encoder_runs_take_turns_and_time_the_run_not_the_wait(model_path, registrar, pair):
    from ugp_core.cpus import available_cpus
    from ugp_core.pipeline.onnx_encoder import OnnxEncoder

    assert OnnxEncoder(model_path, num_threads=available_cpus()).max_concurrent_runs == 1
    encoder = OnnxEncoder(model_path, num_threads=1)
    assert encoder.max_concurrent_runs == available_cpus()
    inputs = preprocess_cloud(pair[1], registrar.config.preprocess)
    timings: dict[str, float] = {}
    for _ in range(encoder.max_concurrent_runs):  # every turn taken: the next run must wait
        encoder._turns.acquire()
    start = time.perf_counter()
    runner = threading.Thread(target=encoder.run, args=(inputs, timings))
    runner.start()
    time.sleep(0.5)
    assert "encode" not in timings  # still waiting for a turn
    for _ in range(encoder.max_concurrent_runs):
        encoder._turns.release()
    runner.join()
    wall_ms = 1e3 * (time.perf_counter() - start)
    assert 0 < timings["encode"] < wall_ms - 400


def test_a_relocated_answer_is_scored_with_the_relocated_model(model_path, pair, monkeypatch):
    """An answer the corridor search moved gets the confidence of the model's RELOCATED entry
    (the verification features only); without one, the estimator's model scores it."""
    import ugp_core.pipeline.registrar as registrar_module
    from ugp_core.pipeline.confidence import RELOCATED, ConfidenceModel
    from ugp_core.pipeline.refine import refine_transform

    registrar = Registrar(model_path, num_threads=1, fallback=None)
    source, target = registrar.encode(pair[0]), registrar.encode(pair[1])
    unmoved = registrar.match(source, target)

    def relocate(source, target, transform, matching):
        start = refine_transform(source, target, transform, matching)
        return dataclasses.replace(start, applied=True, corridor_shift=3.0)

    monkeypatch.setattr(registrar_module, "CORRIDOR_TRIGGER", 2.0)  # every answer is searched
    monkeypatch.setattr(registrar_module, "relocate_along_road", relocate)
    estimator_model = registrar.confidence_model()
    moved = registrar.match(source, target)
    assert moved.corridor_shift == 3.0 and unmoved.corridor_shift == 0.0
    assert registrar.relocated_confidence_model() is estimator_model  # no RELOCATED entry yet

    relocated_model = ConfidenceModel(
        intercept=-1.0,
        weights=(2.0, 0.5, 3.0),
        threshold=0.2,
        calibrated=True,
        provenance="test",
        features=("overlap_fitness", "translation_conditioning", "alignment_sharpness"),
    )
    monkeypatch.setitem(registrar._model.confidence, RELOCATED, relocated_model)
    assert registrar.relocated_confidence_model() is relocated_model
    assert registrar.confidence_model() is estimator_model
    rescored = registrar.match(source, target)
    logit = -1.0 + 2.0 * rescored.fitness + 0.5 * rescored.translation_conditioning
    logit += 3.0 * rescored.alignment_sharpness
    assert rescored.confidence == pytest.approx(1.0 / (1.0 + np.exp(-logit)))
    assert rescored.ok == (rescored.confidence >= 0.2)
