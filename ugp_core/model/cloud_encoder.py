"""Per-cloud encoder with flat positional tensors: the module export/ traces to ONNX.

Inputs in ugp_core.preprocess.ENCODER_INPUT_NAMES order (points_0..4, neighbors_0..4,
subsampling_0..3, upsampling_0..3, bev_image, superpoint_bev_index; `encoder_arrays(inputs)` gives
them as numpy arrays, also for onnxruntime). Outputs (ENCODER_OUTPUT_NAMES): superpoint_feats
(M, coarse_dim) unit rows, fine_feats (N_1, fine_dim). upsampling_0 is accepted but unused (the
decoder stops at stage 1), so exporters may prune it.
"""

from __future__ import annotations

import torch
from torch import nn

from ugp_core.preprocess import (
    ENCODER_INPUT_NAMES,
    ENCODER_OUTPUT_NAMES,
    NUM_STAGES,
    encoder_arrays,
)

from .ugp import UGP

__all__ = ["CloudEncoder", "ENCODER_INPUT_NAMES", "ENCODER_OUTPUT_NAMES", "encoder_arrays"]

S = NUM_STAGES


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
        return self.model.encode(
            points, neighbors, subsampling, upsampling, bev_image, superpoint_bev_index
        )
