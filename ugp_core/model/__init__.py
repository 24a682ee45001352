"""The UGP network in torch (the only torch code besides ugp_core.train and export/).

Entry points: `UGP(config)` (the model), `make_pair_batch` (numpy -> torch training pair),
`UGPLoss` (circle + point matching losses), `CloudEncoder` (per-cloud ONNX export wrapper),
`register_pair_torch` (end-to-end registration).
"""

from .cloud_encoder import ENCODER_INPUT_NAMES, ENCODER_OUTPUT_NAMES, CloudEncoder, encoder_arrays
from .losses import UGPLoss
from .pair_batch import CloudTensors, PairBatch, cloud_tensors, make_pair_batch
from .register import TorchRegistration, register_pair_torch, register_pair_torch_detailed
from .ugp import UGP, UGPOutput

__all__ = [
    "ENCODER_INPUT_NAMES",
    "ENCODER_OUTPUT_NAMES",
    "CloudEncoder",
    "CloudTensors",
    "PairBatch",
    "TorchRegistration",
    "UGP",
    "UGPLoss",
    "UGPOutput",
    "cloud_tensors",
    "encoder_arrays",
    "make_pair_batch",
    "register_pair_torch",
    "register_pair_torch_detailed",
]
