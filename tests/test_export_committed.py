"""The committed ONNX model is the export of the committed checkpoint (CI re-exports it).

Re-exports models/ugp_compact.pt with the documented command (ugp export, 512 superpoint matches,
the calibration file beside the checkpoint), which runs the parity gate, then checks that the
fresh file carries the committed model's metadata and computes the same features.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import pytest

from export.checkpoint import file_sha256
from export.export_model import confidence_path
from export.metadata import read_metadata
from export.sample_clouds import synthetic_scan_sample
from helpers.ci_guard import skip_outside_ci
from ugp_core.assets import bundled_model_path
from ugp_core.cli import main
from ugp_core.pipeline.onnx_encoder import OnnxEncoder
from ugp_core.preprocess import preprocess_cloud

pytestmark = pytest.mark.torch

CHECKPOINT = Path(__file__).resolve().parents[1] / "models" / "ugp_compact.pt"
COMMITTED = bundled_model_path()
# As in models/MODEL_CARD.md; the documented --out is the bundled model, beside its calibration.
EXPORT_COMMAND = [
    "--matching",
    "num_superpoint_correspondences=512",
    "--confidence",
    str(confidence_path(COMMITTED)),
]
SAME_KEYS = (
    "ugp_config",
    "matching",
    "dustbin_score",
    "checkpoint_sha256",
    "model_version",
    "confidence",
    "input_names",
    "output_names",
    "voxel_size",
    "neighbor_limits",
    "opset",
    "training",
)

if not (CHECKPOINT.exists() and COMMITTED.exists()):
    skip_outside_ci(f"no committed model ({CHECKPOINT}, {COMMITTED})")


@pytest.fixture(scope="module")
def fresh_export(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("committed") / "ugp_compact.onnx"
    assert main(["export", str(CHECKPOINT), "--out", str(out), *EXPORT_COMMAND]) == 0
    return out


def test_fresh_export_passes_parity_and_matches_the_committed_metadata(fresh_export):
    fresh, committed = (read_metadata(onnx.load(str(path))) for path in (fresh_export, COMMITTED))
    assert fresh["parity"]["passed"]
    assert fresh["checkpoint_sha256"] == file_sha256(CHECKPOINT)
    for key in SAME_KEYS:
        assert fresh[key] == committed[key], key


def test_fresh_export_computes_the_committed_features(fresh_export):
    fresh, committed = OnnxEncoder(fresh_export, 1), OnnxEncoder(COMMITTED, 1)
    inputs = preprocess_cloud(synthetic_scan_sample(5, 300), committed.metadata.config.preprocess)
    for a, b in zip(fresh.run(inputs), committed.run(inputs), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-5)
