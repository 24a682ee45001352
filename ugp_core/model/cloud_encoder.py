"""Per-cloud encoder with flat positional tensors: the module export/ traces to ONNX.

Input order (ENCODER_INPUT_NAMES): points_0..4 (N_s, 3) float32, neighbors_0..4 (N_s, K_s) int64,
subsampling_0..3 (N_{s+1}, K_s) int64, upsampling_0..3 (N_s,) int64, bev_image (H, W) float32,
superpoint_bev_index (M, 2) int64. Outputs (ENCODER_OUTPUT_NAMES): superpoint_feats (M, coarse_dim)
unit rows, fine_feats (N_1, fine_dim). `encoder_arrays(inputs)` gives the matching numpy tuple
from ugp_core.preprocess.CloudInputs (use it for onnxruntime too).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ugp_core.config import NUM_ENCODER_STAGES
from ugp_core.preprocess import CloudInputs

from .ugp import UGP

S = NUM_ENCODER_STAGES
ENCODER_INPUT_NAMES: tuple[str, ...] = (
    *(f"points_{s}" for s in range(S)),
    *(f"neighbors_{s}" for s in range(S)),
    *(f"subsampling_{s}" for s in range(S - 1)),
    *(f"upsampling_{s}" for s in range(S - 1)),
    "bev_image",
    "superpoint_bev_index",
)
ENCODER_OUTPUT_NAMES: tuple[str, ...] = ("superpoint_feats", "fine_feats")


def encoder_arrays(inputs: CloudInputs) -> tuple[np.ndarray, ...]:
    """Numpy arrays in ENCODER_INPUT_NAMES order (float32 / int64, C-contiguous)."""
    p = inputs.pyramid
    arrays = (
        *(x.astype(np.float32, copy=False) for x in p.points),
        *p.neighbors,
        *p.subsampling,
        *p.upsampling,
        inputs.bev_image.astype(np.float32, copy=False),
        inputs.superpoint_bev_index,
    )
    return tuple(np.ascontiguousarray(a) for a in arrays)


class CloudEncoder(nn.Module):
    def __init__(self, model: UGP):
        super().__init__()
        if model.config.model.cross_attention:
            raise ValueError("a cross-attention model has no per-cloud encoder")
        self.model = model

    def forward(self, *tensors: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """tensors in ENCODER_INPUT_NAMES order -> (superpoint_feats, fine_feats)."""
        points = list(tensors[0:S])
        neighbors = list(tensors[S : 2 * S])
        subsampling = list(tensors[2 * S : 3 * S - 1])
        upsampling = list(tensors[3 * S - 1 : 4 * S - 2])
        bev_image, superpoint_bev_index = tensors[4 * S - 2], tensors[4 * S - 1]
        return self.model.encode(points, neighbors, subsampling, upsampling, bev_image, superpoint_bev_index)
