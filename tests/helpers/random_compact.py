"""The seeded random-init compact model that the export and pipeline tests share. Holds no tests.

Random weights say nothing about accuracy; what they pin is that the ONNX export and the
onnxruntime pipeline compute what the torch model computes. test_export_parity writes its CLI
export into export_dir(); the pipeline tests reuse that model.onnx when it is already there
(same weights) and export it themselves otherwise.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from export import export_model, random_init_model
from ugp_core.model import UGP

SEED = 0


def random_compact_model() -> UGP:
    """A fresh compact model with the shared seeded random weights."""
    return random_init_model("compact", SEED)


def export_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The session's folder of the shared export (created if missing)."""
    directory = tmp_path_factory.getbasetemp() / "ugp_random_compact"
    directory.mkdir(exist_ok=True)
    return directory


def shared_export(model: UGP, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """export_dir()/model.onnx: test_export_parity's export when it ran first, else `model`
    (random_compact_model()) exported now."""
    path = export_dir(tmp_path_factory) / "model.onnx"
    if not path.exists():
        export_model(model, path)
    return path
