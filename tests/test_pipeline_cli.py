"""`ugp register SOURCE TARGET --json`: reads any ugp_core.io format and prints exactly the
result object; unusable input exits with status 2 and a message naming the file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from export.sample_clouds import synthetic_scan_sample
from helpers.random_compact import random_compact_model, shared_export
from helpers.result_fields import RESULT_KEYS
from ugp_core.cli import main
from ugp_core.geometry import apply_transform, make_transform, rotation_about_z
from ugp_core.io import read_points, write_points
from ugp_core.pipeline import Registrar

pytestmark = pytest.mark.torch


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    return shared_export(random_compact_model(), tmp_path_factory)


@pytest.fixture(scope="module")
def scan_files(tmp_path_factory):
    """A .ply source and a KITTI .bin target of one scene (the target rotated by 10 deg)."""
    directory = tmp_path_factory.mktemp("scans")
    source = synthetic_scan_sample(5, 300)
    target = apply_transform(
        synthetic_scan_sample(5, 380), make_transform(rotation_about_z(0.17), np.zeros(3))
    )
    write_points(directory / "source.ply", source)
    write_points(directory / "target.bin", target.astype(np.float32))
    return directory / "source.ply", directory / "target.bin"


def test_json_output_is_exactly_the_result_object(model_path, scan_files, capsys):
    source, target = scan_files
    assert (
        main(
            [
                "register",
                str(source),
                str(target),
                "--model",
                str(model_path),
                "--json",
                "--threads",
                "1",
            ]
        )
        == 0
    )
    result = json.loads(capsys.readouterr().out)
    assert set(result) == RESULT_KEYS
    transform = np.array(result["transform"])
    assert transform.shape == (4, 4) and np.isfinite(transform).all()
    assert isinstance(result["ok"], bool) and 0.0 <= result["confidence"] <= 1.0
    assert result["estimator"] == "ransac"  # the default, named in the answer
    assert set(result["timings_ms"]) == {
        "read",
        "preprocess",
        "encode",
        "match",
        "estimate",
        "refine",
        "total",
    }
    assert result["timings_ms"]["read"] > 0
    # The same clouds through the library give the same transform (formats read losslessly).
    direct = Registrar(model_path, num_threads=1).register(read_points(source), read_points(target))
    np.testing.assert_allclose(transform, direct.transform, rtol=0, atol=1e-12)
    assert result["inliers"] == direct.inliers


def test_human_output_and_ransac(model_path, scan_files, capsys):
    source, target = scan_files
    assert (
        main(
            [
                "register",
                str(source),
                str(target),
                "--model",
                str(model_path),
                "--estimator",
                "ransac",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "transform (target ~= T @ source)" in out and "(ransac)" in out


def test_unreadable_or_unusable_input_exits_2(model_path, scan_files, tmp_path, capsys):
    source, _ = scan_files
    corrupt = tmp_path / "corrupt.pcd"
    corrupt.write_bytes(b"VERSION .7\nFIELDS x y\nnot a pcd body")
    assert main(["register", str(source), str(corrupt), "--model", str(model_path), "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "corrupt.pcd" in captured.err
    tiny = tmp_path / "tiny.npy"
    np.save(tiny, np.zeros((2, 3), np.float32))
    assert main(["register", str(tiny), str(source), "--model", str(model_path)]) == 2
    assert "source: too few points: 2" in capsys.readouterr().err
    assert main(["register", str(source), str(source), "--model", str(tmp_path / "none.onnx")]) == 2
    assert "ugp export" in capsys.readouterr().err


def test_a_model_that_is_not_ours_exits_2_naming_it(model_path, scan_files, tmp_path, capsys):
    """Not an ONNX file, or an export whose confidence was calibrated with the earlier gate: a
    message naming the file and what to do, no traceback."""
    import onnx

    source, _ = scan_files
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a model")
    assert main(["register", str(source), str(source), "--model", str(junk)]) == 2
    assert "junk.onnx: onnxruntime cannot load it" in capsys.readouterr().err
    proto = onnx.load(str(model_path))
    kept = [(p.key, p.value) for p in proto.metadata_props if p.key != "confidence"]
    del proto.metadata_props[:]
    for key, value in kept:
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    gate = {"intercept": 0.0, "weights": [1.0, 1.0, 1.0], "threshold": 0.5, "calibrated": True}
    gate |= {"provenance": "old", "min_alignment_sharpness": 0.05}
    entry = proto.metadata_props.add()
    entry.key, entry.value = "confidence", json.dumps({"ransac": gate})
    old = tmp_path / "old_gate.onnx"
    onnx.save(proto, str(old))
    assert main(["register", str(source), str(source), "--model", str(old)]) == 2
    err = capsys.readouterr().err
    assert "old_gate.onnx: confidence metadata" in err and "calibrate_confidence" in err
