"""Metadata of an exported UGP encoder: the ONNX metadata_props keys and their parsed form.

export/ writes these keys (each value a JSON string); the Registrar reads them back, so an ONNX file
alone rebuilds preprocessing, matching and confidence exactly as the model was trained and exported.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from ugp_core.config import UGPConfig
from ugp_core.pipeline.confidence import RELOCATED, UNCALIBRATED_PRIOR, ConfidenceModel

ONNX_MODEL_FORMAT = "ugp-onnx-encoder-v1"

KEY_FORMAT = "format"
KEY_CONFIG = "ugp_config"  # the full UGPConfig.to_dict()
KEY_VOXEL_SIZE = "voxel_size"  # input grid (stage-0 voxel, m), from the config for quick reading
KEY_NEIGHBOR_LIMITS = "neighbor_limits"  # per-stage limits, copy of the config
KEY_DUSTBIN = "dustbin_score"  # learned Sinkhorn dustbin score
KEY_MATCHING = "matching"  # MatchingConfig.to_dict(), copy of the config
KEY_TRAINING = "training"  # training data / run summary of the checkpoint
KEY_CHECKPOINT_SHA256 = "checkpoint_sha256"
KEY_OPSET = "opset"
KEY_INPUT_NAMES = "input_names"  # graph inputs, in order (unused encoder inputs are pruned)
KEY_OUTPUT_NAMES = "output_names"
KEY_MODEL_NAME = "model_name"
KEY_MODEL_VERSION = "model_version"
KEY_CONFIDENCE = "confidence"  # {estimator or RELOCATED: ConfidenceModel.to_dict()}
KEY_PARITY = "parity"  # ONNX-vs-torch figures measured at export time
KEY_EXPORTER = "exporter"  # torch / onnx versions and exporter kind
# {"level", "onnxruntime"}: the graph was saved as onnxruntime optimised it (export/cpu_graph.py)
KEY_GRAPH_OPTIMIZATION = "graph_optimization"

REQUIRED_KEYS = (
    KEY_FORMAT,
    KEY_CONFIG,
    KEY_DUSTBIN,
    KEY_INPUT_NAMES,
    KEY_OUTPUT_NAMES,
    KEY_MODEL_NAME,
    KEY_MODEL_VERSION,
)


def encode_metadata(values: dict[str, Any]) -> dict[str, str]:
    """{key: JSON-able value} -> {key: JSON string} (the form ONNX metadata_props hold)."""
    return {key: json.dumps(value, sort_keys=True) for key, value in values.items()}


def json_safe(value: Any) -> Any:
    """A registrar's metadata (or any part of it) with numpy scalars and arrays turned into plain
    Python values and tuples into lists, so json.dumps accepts it. Stand-in registrars and other
    models may report numpy values; what decode_metadata returns is already plain."""
    if isinstance(value, dict):
        return {str(key): json_safe(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(item) for item in value]
    if isinstance(value, (np.ndarray, np.generic)):
        return value.tolist()
    return value


def decode_metadata(props: dict[str, str]) -> dict[str, Any]:
    """Inverse of encode_metadata. Raises ValueError on a non-JSON value."""
    decoded = {}
    for key, text in props.items():
        try:
            decoded[key] = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"model metadata {key!r} is not JSON: {exc}") from exc
    return decoded


@dataclass(frozen=True)
class ModelMetadata:
    config: UGPConfig
    dustbin_score: float
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    name: str
    version: str
    confidence: dict[str, ConfidenceModel]  # per estimator (config.ESTIMATORS), and RELOCATED
    values: dict[str, Any]  # every decoded key, for display (GET /v1/model)

    @property
    def graph_optimized(self) -> bool:
        """The graph was saved optimised (export/cpu_graph.py): sessions need no passes."""
        return KEY_GRAPH_OPTIMIZATION in self.values

    def confidence_model(self, estimator: str) -> ConfidenceModel:
        return self.confidence.get(estimator, UNCALIBRATED_PRIOR)

    def relocated_confidence_model(self, estimator: str) -> ConfidenceModel:
        """The model of answers the corridor search moved (ugp_core.pipeline.confidence), else
        `estimator`'s."""
        return self.confidence.get(RELOCATED) or self.confidence_model(estimator)

    @classmethod
    def from_props(cls, props: dict[str, str], source: str) -> ModelMetadata:
        """Parse ONNX custom metadata; `source` names the file in error messages."""
        values = decode_metadata(props)
        missing = [key for key in REQUIRED_KEYS if key not in values]
        if missing:
            raise ValueError(f"{source}: not a UGP encoder export (metadata lacks {missing})")
        if values[KEY_FORMAT] != ONNX_MODEL_FORMAT:
            raise ValueError(
                f"{source}: model format {values[KEY_FORMAT]!r}, expected {ONNX_MODEL_FORMAT!r}"
            )
        try:
            confidence = {
                estimator: ConfidenceModel.from_dict(params)
                for estimator, params in values.get(KEY_CONFIDENCE, {}).items()
            }
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{source}: confidence metadata: {exc}") from exc
        return cls(
            config=UGPConfig.from_dict(values[KEY_CONFIG]),
            dustbin_score=float(values[KEY_DUSTBIN]),
            input_names=tuple(values[KEY_INPUT_NAMES]),
            output_names=tuple(values[KEY_OUTPUT_NAMES]),
            name=str(values[KEY_MODEL_NAME]),
            version=str(values[KEY_MODEL_VERSION]),
            confidence=confidence,
            values=values,
        )
