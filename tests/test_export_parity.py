"""`ugp export` of a (random-init, seeded) compact checkpoint: opset, dynamic axes, metadata, and
the ONNX-vs-torch parity gate on real preprocessed clouds of two sizes."""

from __future__ import annotations

import importlib
import json

import numpy as np
import onnx
import pytest
import torch

from export import PARITY_TOLERANCE, ParityError, ParityReport, check_parity
from export.checkpoint import file_sha256
from export.export_model import confidence_path
from export.metadata import read_metadata
from export.onnx_export import check_example_sizes, dynamic_axes, written_opset
from export.parity import CloudParity
from export.sample_clouds import synthetic_scan_sample
from helpers.random_compact import export_dir, random_compact_model
from ugp_core.cli import main
from ugp_core.config import UGPConfig
from ugp_core.pipeline.confidence import ConfidenceModel
from ugp_core.preprocess import named_encoder_arrays, preprocess_cloud
from ugp_core.train.export_weights import WEIGHTS_FORMAT

pytestmark = pytest.mark.torch

RANSAC_CALIBRATION = ConfidenceModel(-4.0, (1.0, 3.0, 2.0), 0.6, True, "test calibration")


@pytest.fixture(scope="module")
def model():
    return random_compact_model()


@pytest.fixture(scope="module")
def exported(model, tmp_path_factory):
    """(checkpoint path, onnx path, CLI stdout): a weights file + calibration JSON exported by
    the CLI. Also the model the test_pipeline_* files reuse (same seed)."""
    directory = export_dir(tmp_path_factory)
    checkpoint = directory / "ugp_random.pt"
    torch.save(
        {
            "format": WEIGHTS_FORMAT,
            "state_dict": model.state_dict(),
            "ugp_config": model.config.to_dict(),
            "summary": {"data": "none (random init)", "iteration": 0},
        },
        checkpoint,
    )
    confidence_path(checkpoint).write_text(json.dumps({"ransac": RANSAC_CALIBRATION.to_dict()}))
    out = directory / "model.onnx"
    assert main(["export", str(checkpoint), "--out", str(out)]) == 0
    return checkpoint, out


@pytest.fixture(scope="module")
def metadata(exported):
    return read_metadata(onnx.load(str(exported[1])))


def test_parity_gate_passed_on_two_sizes(metadata):
    parity = metadata["parity"]
    assert parity["passed"] and parity["max_relative"] <= PARITY_TOLERANCE
    sizes = [tuple(c["num_points"]) for c in parity["clouds"]]
    assert len(sizes) >= 2 and all(a != b for a, b in zip(sizes[0], sizes[1], strict=True))
    for cloud in parity["clouds"]:
        for output in ("superpoint", "fine"):
            assert cloud[f"{output}_max_abs"] <= PARITY_TOLERANCE * cloud[f"{output}_scale"]
    assert parity["pairs"] and all(
        p["agree"] and p["num_correspondences"] > 0 for p in parity["pairs"]
    )


def test_opset_17_and_dynamic_point_axes(model, exported):
    proto = onnx.load(str(exported[1]))
    onnx.checker.check_model(proto, full_check=True)
    assert written_opset(proto) == 17
    axes = dynamic_axes()
    for value in list(proto.graph.input) + list(proto.graph.output):
        dims = value.type.tensor_type.shape.dim
        if value.name == "bev_image":  # H x W fixed by the BEV config
            assert [d.dim_value for d in dims] == [model.config.preprocess.bev.image_size] * 2
            continue
        assert dims[0].dim_param == axes[value.name][0]
        assert all(d.dim_value > 0 for d in dims[1:])  # K_s, 3, 2 and feature widths stay static
    widths = {v.name: v.type.tensor_type.shape.dim[1].dim_value for v in proto.graph.output}
    assert widths == {
        "superpoint_feats": model.config.model.coarse_dim,
        "fine_feats": model.config.model.fine_dim,
    }


def test_the_graph_is_saved_optimised_and_served_without_passes(
    exported, metadata, monkeypatch, tmp_path
):
    import onnxruntime as ort

    from export.cpu_graph import SAVED_LEVEL
    from ugp_core.pipeline import onnx_encoder
    from ugp_core.pipeline.onnx_encoder import GRAPH_OPTIMIZATION_ENV, OnnxEncoder

    assert metadata["graph_optimization"] == {"level": SAVED_LEVEL, "onnxruntime": ort.__version__}
    saved = onnx.load(str(exported[1])).graph
    assert any(node.domain == "com.microsoft" for node in saved.node)
    # Intermediate shapes are saved (onnxruntime's passes drop them; sessions plan buffers by them)
    assert len(saved.value_info) >= 0.8 * len(saved.node)
    levels = []
    session = onnx_encoder._session
    monkeypatch.setattr(
        onnx_encoder,
        "_session",
        lambda path, level, *rest: levels.append(level) or session(path, level, *rest),
    )
    monkeypatch.delenv(GRAPH_OPTIMIZATION_ENV, raising=False)
    assert OnnxEncoder(exported[1], 1).metadata.graph_optimized
    assert levels == [ort.GraphOptimizationLevel.ORT_DISABLE_ALL]  # one session, no passes
    # An export without the mark (made before this step) is optimised by its session, as before.
    proto = onnx.load(str(exported[1]))
    kept = [p for p in proto.metadata_props if p.key != "graph_optimization"]
    del proto.metadata_props[:]
    proto.metadata_props.extend(kept)
    older = tmp_path / "older.onnx"
    onnx.save(proto, older)
    levels.clear()
    assert not OnnxEncoder(older, 1).metadata.graph_optimized
    assert levels == [
        ort.GraphOptimizationLevel.ORT_DISABLE_ALL,
        ort.GraphOptimizationLevel.ORT_ENABLE_ALL,
    ]


def test_metadata_rebuilds_the_model_configuration(model, exported, metadata):
    checkpoint, out = exported
    assert UGPConfig.from_dict(metadata["ugp_config"]) == model.config
    pyramid = model.config.preprocess.pyramid
    assert metadata["voxel_size"] == pyramid.voxel(0)
    assert metadata["neighbor_limits"] == list(pyramid.neighbor_limits)
    assert metadata["dustbin_score"] == pytest.approx(model.dustbin_score)
    assert metadata["matching"] == model.config.matching.to_dict()
    assert metadata["checkpoint_sha256"] == file_sha256(checkpoint)
    assert metadata["model_version"].endswith(file_sha256(checkpoint)[:12])
    assert metadata["training"]["data"] == "none (random init)"
    assert metadata["opset"] == 17 and metadata["model_name"] == "ugp-compact"
    graph_inputs = [v.name for v in onnx.load(str(out)).graph.input]
    assert metadata["input_names"] == graph_inputs and "upsampling_0" not in graph_inputs
    assert metadata["output_names"] == ["superpoint_feats", "fine_feats"]
    # The calibration file next to the checkpoint travels into the export.
    assert ConfidenceModel.from_dict(metadata["confidence"]["ransac"]) == RANSAC_CALIBRATION
    assert "lgr" not in metadata["confidence"]


def test_parity_check_detects_a_model_that_differs(model, exported):
    """The gate must fail when torch and ONNX disagree: perturb one weight slightly."""
    other = random_compact_model()
    with torch.no_grad():
        next(other.attention.parameters()).add_(1e-2)
    clouds = [(f"az{a}", synthetic_scan_sample(11, a)) for a in (120, 160)]
    report = check_parity(other, exported[1], clouds)
    assert not report.passed and report.max_relative > 100 * PARITY_TOLERANCE
    assert check_parity(model, exported[1], clouds).passed


def test_export_refuses_example_inputs_with_repeated_or_unit_sizes(model):
    inputs = preprocess_cloud(synthetic_scan_sample(11, 160), model.config.preprocess)
    named = named_encoder_arrays(inputs)
    check_example_sizes(named)
    repeated = dict(named, points_3=named["points_4"])
    with pytest.raises(ValueError, match="num_points_3"):
        check_example_sizes(repeated)
    unit = dict(named, points_4=named["points_4"][:1])
    with pytest.raises(ValueError, match="num_points_4"):
        check_example_sizes(unit)


def test_failed_parity_writes_nothing(model, tmp_path, monkeypatch):
    export_module = importlib.import_module(
        "export.export_model"
    )  # the package re-exports a same-named function

    failing = ParityReport(clouds=[CloudParity("forced", [1, 1, 1, 1, 1], 1.0, 1.0, 1.0, 1.0)])
    monkeypatch.setattr(export_module, "check_parity", lambda *args: failing)
    clouds = [(f"az{a}", synthetic_scan_sample(11, a)) for a in (150, 120)]
    with pytest.raises(ParityError):
        export_module.export_model(model, tmp_path / "model.onnx", clouds=clouds)
    assert list(tmp_path.iterdir()) == []


def test_matching_override_reaches_the_metadata_and_spares_the_callers_model(
    model, tmp_path, monkeypatch
):
    export_module = importlib.import_module("export.export_model")
    seen = []

    def record_parity(exported_model, path, clouds):
        seen.append(exported_model.config.matching)
        return ParityReport(clouds=[CloudParity("stub", [1, 1, 1, 1, 1], 0.0, 0.0, 1.0, 1.0)])

    monkeypatch.setattr(export_module, "check_parity", record_parity)
    clouds = [(f"az{a}", synthetic_scan_sample(11, a)) for a in (150, 120)]
    original = model.config
    result = export_module.export_model(
        model,
        tmp_path / "model.onnx",
        clouds=clouds,
        matching={"num_superpoint_correspondences": 96, "topk": 3},
    )
    expected = {**original.matching.to_dict(), "num_superpoint_correspondences": 96, "topk": 3}
    assert result.metadata["matching"] == expected
    assert result.metadata["ugp_config"]["matching"] == expected
    assert seen[0].num_superpoint_correspondences == 96  # parity ran with the exported settings
    assert model.config is original and original.matching.topk != 3


def test_export_cli_rejects_an_unknown_matching_field(exported, tmp_path, capsys):
    out = tmp_path / "model.onnx"
    assert (
        main(["export", str(exported[0]), "--out", str(out), "--matching", "num_superpoints=3"])
        == 2
    )
    message = capsys.readouterr().err
    assert "num_superpoints=3" in message and "num_superpoint_correspondences" in message
    assert not out.exists()


def test_parity_allows_only_near_tie_swaps_at_the_top_k_cutoff():
    compare = importlib.import_module("export.parity")._compare_selections
    torch_side = (np.array([0, 1, 2]), np.array([0, 1, 2]), np.array([0.9, 0.5, 0.3], np.float32))
    tie = (np.array([0, 1, 3]), np.array([0, 1, 3]), np.array([0.9, 0.5, 0.30002], np.float32))
    real = (np.array([0, 3, 2]), np.array([0, 3, 2]), np.array([0.9, 0.6, 0.3], np.float32))
    same = compare(torch_side, torch_side)
    assert same.identical and same.agree and same.swapped == 0
    near = compare(torch_side, tie)
    assert not near.identical and near.agree and near.swapped == 2
    different = compare(torch_side, real)  # (1, 1) at 0.5 left the top-k: far above the cut-off
    assert not different.agree and different.swapped == 2
