"""Inference pipeline (numpy + onnxruntime, no torch): preprocess -> ONNX encoder -> numpy
coarse-to-fine matching -> LGR / RANSAC -> calibrated confidence.

    registrar = Registrar()                           # bundled models/ugp_compact.onnx
    result = registrar.register(source_points, target_points)
    result.transform, result.ok, result.confidence    # target ~= transform @ source
    enc = registrar.encode(points)                    # cacheable, serialisable (enc.to_bytes())
    result = registrar.match(enc_source, enc_target)
"""

from ugp_core.pipeline.encoding import Encoding
from ugp_core.pipeline.errors import InvalidPointCloud
from ugp_core.pipeline.registrar import DEFAULT_MODEL_PATH, Registrar
from ugp_core.pipeline.registration import Registration

__all__ = ["DEFAULT_MODEL_PATH", "Encoding", "InvalidPointCloud", "Registrar", "Registration"]
