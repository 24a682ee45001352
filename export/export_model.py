"""Checkpoint -> ONNX encoder with metadata, checked (onnx.checker + parity) before it is written,
its graph saved as onnxruntime optimises it for CPUs (export/cpu_graph.py).

    export_checkpoint("models/ugp_compact.pt", "ugp_core/assets/ugp_compact.onnx")

The file appears at `out` only after the checker and the parity check pass (written to a
temporary sibling first), so a failed export never leaves a model the service would load.
Confidence parameters come from `<stem>.confidence.json` next to the checkpoint, else next to
`out` (where the calibration step writes it beside the model it calibrates), so re-exports keep
the calibration.
"""

from __future__ import annotations

import copy
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import torch

from export.checkpoint import load_checkpoint_model
from export.cpu_graph import optimize_graph
from export.metadata import build_metadata, read_metadata, set_metadata, weights_sha256
from export.onnx_export import DEFAULT_OPSET, export_encoder
from export.parity import ParityError, ParityReport, check_parity
from export.sample_clouds import parity_clouds, trace_cloud
from ugp_core.config import get_config
from ugp_core.model import UGP
from ugp_core.pipeline.confidence import ConfidenceModel
from ugp_core.pipeline.model_metadata import KEY_PARITY
from ugp_core.preprocess import preprocess_cloud

CONFIDENCE_SUFFIX = ".confidence.json"


@dataclass(frozen=True)
class ExportResult:
    path: Path
    metadata: dict[str, Any]
    parity: ParityReport
    seconds: float  # wall time of trace + checks + write


def confidence_path(model_path: str | os.PathLike) -> Path:
    """Where calibration parameters of a model (checkpoint or ONNX) live: <stem>.confidence.json."""
    path = Path(model_path)
    return path.with_name(path.stem + CONFIDENCE_SUFFIX)


def read_confidence(path: str | os.PathLike) -> dict[str, ConfidenceModel]:
    """{estimator: ConfidenceModel} from a calibration JSON file."""
    data = json.loads(Path(path).read_text())
    return {estimator: ConfidenceModel.from_dict(params) for estimator, params in data.items()}


def random_init_model(config_name: str = "compact", seed: int = 0) -> UGP:
    """An untrained model with reproducible weights (tests, benchmarks, CI before training)."""
    torch.manual_seed(seed)
    return UGP(get_config(config_name)).eval()


def export_model(
    model: UGP,
    out: str | os.PathLike,
    *,
    checkpoint_sha256: str | None = None,
    training: dict[str, Any] | None = None,
    confidence: dict[str, ConfidenceModel] | None = None,
    clouds: list[tuple[str, np.ndarray]] | None = None,
    opset: int = DEFAULT_OPSET,
    matching: dict[str, Any] | None = None,
) -> ExportResult:
    """Export `model` to `out`; raises ParityError (and writes nothing at `out`) on a mismatch.
    clouds: [(name, (N, 3) float32)] parity clouds of >= 2 sizes; the first one is also traced
    (default: export.sample_clouds, which traces a third cloud). matching: MatchingConfig fields
    that replace the model's in the exported metadata (inference-only settings such as the number
    of superpoint correspondences; they never change the encoder graph)."""
    start = time.perf_counter()
    out = Path(out)
    model.eval()
    if matching:
        model = copy.copy(model)  # shares the weights; the caller's model keeps its own config
        model.config = model.config.replace(matching=matching)
    if clouds is None:
        clouds, example_points = parity_clouds(), trace_cloud()
    else:
        example_points = clouds[0][1]
    example = preprocess_cloud(example_points, model.config.preprocess)
    proto = export_encoder(model, example, opset)
    values = build_metadata(
        config=model.config,
        dustbin_score=model.dustbin_score,
        input_names=[value.name for value in proto.graph.input],
        output_names=[value.name for value in proto.graph.output],
        opset=opset,
        checkpoint_sha256=checkpoint_sha256,
        weights_digest=weights_sha256(model),
        training=training if training is not None else {"trained": False},
        confidence=confidence or {},
    )
    proto.producer_name, proto.doc_string = (
        "ugp export",
        f"UGP per-cloud encoder ({model.config.name})",
    )
    set_metadata(proto, values)
    onnx.checker.check_model(proto, full_check=True)
    # Checked as exported (the checker knows no com.microsoft kernels), served as optimised.
    proto = optimize_graph(proto)

    out.parent.mkdir(parents=True, exist_ok=True)
    staging = out.with_name(out.name + ".partial")
    try:
        onnx.save(proto, staging)
        report = check_parity(model, staging, clouds)
        if not report.passed:
            raise ParityError(
                "ONNX export does not reproduce torch (relative tolerance "
                f"{report.tolerance:g}):\n{report.summary()}"
            )
        set_metadata(proto, {KEY_PARITY: report.to_dict()})
        onnx.save(proto, staging)
        os.replace(staging, out)
    finally:
        staging.unlink(missing_ok=True)
    return ExportResult(out, read_metadata(proto), report, time.perf_counter() - start)


def export_checkpoint(
    checkpoint: str | os.PathLike,
    out: str | os.PathLike,
    *,
    confidence_file: str | os.PathLike | None = None,
    clouds: list[tuple[str, np.ndarray]] | None = None,
    opset: int = DEFAULT_OPSET,
    matching: dict[str, Any] | None = None,
) -> ExportResult:
    """Export a models/*.pt weights file or a training checkpoint (see export_model)."""
    loaded = load_checkpoint_model(checkpoint)
    if confidence_file is not None:
        candidates = [Path(confidence_file)]
    else:
        candidates = [confidence_path(checkpoint), confidence_path(out)]
    calibration = next((path for path in candidates if path.is_file()), None)
    confidence = read_confidence(calibration) if calibration is not None else None
    return export_model(
        loaded.model,
        out,
        checkpoint_sha256=loaded.sha256,
        training=loaded.training,
        confidence=confidence,
        clouds=clouds,
        opset=opset,
        matching=matching,
    )
