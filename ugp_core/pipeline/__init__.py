"""Inference pipeline (numpy + onnxruntime, no torch): preprocess -> ONNX encoder -> numpy
coarse-to-fine matching -> LGR / RANSAC -> calibrated confidence.

    registrar = Registrar()                           # bundled ugp_core/assets/ugp_compact.onnx
    result = registrar.register(source_points, target_points)
    result.transform, result.ok, result.confidence    # target ~= transform @ source
    enc = registrar.encode(points)                    # cacheable, serialisable (enc.to_bytes())
    result = registrar.match(enc_source, enc_target)
"""

from typing import Any

from ugp_core.pipeline.encoding import Encoding
from ugp_core.pipeline.errors import InvalidPointCloud
from ugp_core.pipeline.registration import Registration

__all__ = ["DEFAULT_MODEL_PATH", "Encoding", "InvalidPointCloud", "Registrar", "Registration"]
_NEEDS_ONNXRUNTIME = ("DEFAULT_MODEL_PATH", "Registrar")


def __getattr__(name: str) -> Any:
    # The Registrar needs onnxruntime (serve extra). Loading it on first use lets code without
    # onnxruntime (training's torch reference path, ugp_core.pipeline.cache users) import the
    # package for Encoding, errors and the numpy matching.
    if name in _NEEDS_ONNXRUNTIME:
        from ugp_core.pipeline import registrar

        return getattr(registrar, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
