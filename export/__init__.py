"""Export a trained torch checkpoint to ONNX, with the metadata inference needs and a parity check.

    from export import export_checkpoint
    result = export_checkpoint("models/ugp_compact.pt", "ugp_core/assets/ugp_compact.onnx")
    result.parity.max_abs, result.metadata["opset"]

CLI: `ugp export CHECKPOINT --out PATH` (or `--random-init compact` for an untrained model).
"""

from export.export_model import ExportResult, export_checkpoint, export_model, random_init_model
from export.parity import PARITY_TOLERANCE, ParityError, ParityReport, check_parity

__all__ = [
    "PARITY_TOLERANCE",
    "ExportResult",
    "ParityError",
    "ParityReport",
    "check_parity",
    "export_checkpoint",
    "export_model",
    "random_init_model",
]
