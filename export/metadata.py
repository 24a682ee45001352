"""The metadata an exported encoder carries (ONNX metadata_props, one JSON string per key).

Keys are defined in ugp_core.pipeline.model_metadata (the reader); this module assembles values."""

from __future__ import annotations

import hashlib
import json
from typing import Any

import onnx
import torch

import ugp_core
from ugp_core.config import UGPConfig
from ugp_core.pipeline import model_metadata as keys
from ugp_core.pipeline.confidence import ConfidenceModel

EXPORTER = "torch.onnx.export (TorchScript, dynamo=False)"


def weights_sha256(model: torch.nn.Module) -> str:
    """Digest of the state dict (names, dtypes, shapes, bytes) for models without a file."""
    digest = hashlib.sha256()
    for name, tensor in sorted(model.state_dict().items()):
        tensor = tensor.detach().cpu().contiguous()
        digest.update(f"{name}:{tensor.dtype}:{tuple(tensor.shape)}".encode())
        digest.update(tensor.numpy().tobytes())
    return digest.hexdigest()


def build_metadata(
    *,
    config: UGPConfig,
    dustbin_score: float,
    input_names: list[str],
    output_names: list[str],
    opset: int,
    checkpoint_sha256: str | None,
    weights_digest: str,
    training: dict[str, Any],
    confidence: dict[str, ConfidenceModel],
) -> dict[str, Any]:
    """Every metadata value (JSON-able) except the parity figures, which come after the check."""
    pyramid = config.preprocess.pyramid
    identity = checkpoint_sha256 or weights_digest
    return {
        keys.KEY_FORMAT: keys.ONNX_MODEL_FORMAT,
        keys.KEY_CONFIG: config.to_dict(),
        keys.KEY_VOXEL_SIZE: pyramid.voxel(0),
        keys.KEY_NEIGHBOR_LIMITS: list(pyramid.neighbor_limits),
        keys.KEY_DUSTBIN: dustbin_score,
        keys.KEY_MATCHING: config.matching.to_dict(),
        # Training summaries may hold numpy scalars or paths: stringify anything JSON lacks.
        keys.KEY_TRAINING: json.loads(json.dumps(training, default=str)),
        keys.KEY_CHECKPOINT_SHA256: checkpoint_sha256,
        keys.KEY_OPSET: opset,
        keys.KEY_INPUT_NAMES: input_names,
        keys.KEY_OUTPUT_NAMES: output_names,
        keys.KEY_MODEL_NAME: f"ugp-{config.name}",
        keys.KEY_MODEL_VERSION: f"{ugp_core.__version__}+{identity[:12]}",
        keys.KEY_CONFIDENCE: {
            estimator: model.to_dict() for estimator, model in confidence.items()
        },
        keys.KEY_EXPORTER: {
            "exporter": EXPORTER,
            "torch": torch.__version__,
            "onnx": onnx.__version__,
        },
    }


def set_metadata(proto: onnx.ModelProto, values: dict[str, Any]) -> None:
    """Write values into proto.metadata_props, replacing entries with the same keys."""
    encoded = keys.encode_metadata(values)
    kept = [(p.key, p.value) for p in proto.metadata_props if p.key not in encoded]
    del proto.metadata_props[:]
    for key, value in kept + sorted(encoded.items()):
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value


def read_metadata(proto: onnx.ModelProto) -> dict[str, Any]:
    """Decoded metadata of a model proto."""
    return keys.decode_metadata({p.key: p.value for p in proto.metadata_props})
