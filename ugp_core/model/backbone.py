"""KPConv-FPN point encoder (5 stages) and decoder (to the fine level, stage 1).

Layout of GeoTransformer's KITTI backbone, widths from ModelConfig (c = init_dim, D_s = 2^(s+1) c):
    stage 0:  ConvBlock(input_dim -> c), ResidualBlock(c -> D_0)
    stage s:  strided ResidualBlock(D_{s-1} -> D_{s-1}) from stage s-1 onto stage s (its radius is
              stage s-1's, matching Pyramid.subsampling[s-1]), ResidualBlock(D_{s-1} -> D_s),
              ResidualBlock(D_s -> D_s)
KPConv radius of stage s = pyramid radius(s) (radius_scale x scale(s)),
       sigma = sigma_scale x scale(s).

Decoder (the paper's change to GeoTransformer): it starts from the ATTENTION output at the coarse
level instead of the raw stage-4 features, then three nearest-upsampling steps
    stage 3: Unary(coarse_dim + D_3 -> D_3); stage 2: Unary(D_3 + D_2 -> D_2);
    stage 1: Linear(D_2 + D_1 -> fine_dim)
each concatenating [upsampled, encoder skip] as GeoTransformer does.
"""

from __future__ import annotations

import torch
from torch import nn

from ugp_core.config import NUM_ENCODER_STAGES, ModelConfig
from ugp_core.geometry import PyramidConfig
from ugp_core.preprocess import FINE_STAGE

from .blocks import ConvBlock, ResidualBlock, UnaryBlock
from .kpconv import KernelGeometry, gather_rows


class KPConvFPNEncoder(nn.Module):
    def __init__(self, model: ModelConfig, pyramid: PyramidConfig):
        super().__init__()
        dims = model.encoder_dims()
        k, g = model.kernel_size, model.group_norm
        self.kernels = nn.ModuleList(
            KernelGeometry(k, pyramid.radius(s), model.sigma_scale * pyramid.scale(s))
            for s in range(NUM_ENCODER_STAGES)
        )
        self.stem = nn.ModuleList(
            [
                ConvBlock(model.input_dim, model.init_dim, k, g),
                ResidualBlock(model.init_dim, dims[0], k, g),
            ]
        )
        self.stages = nn.ModuleList(
            nn.ModuleList(
                [
                    ResidualBlock(dims[s - 1], dims[s - 1], k, g, strided=True),
                    ResidualBlock(dims[s - 1], dims[s], k, g),
                    ResidualBlock(dims[s], dims[s], k, g),
                ]
            )
            for s in range(1, NUM_ENCODER_STAGES)
        )

    def forward(
        self,
        points: list[torch.Tensor],
        neighbors: list[torch.Tensor],
        subsampling: list[torch.Tensor],
    ) -> list[torch.Tensor]:
        """points[s] (N_s, 3); neighbors[s] (N_s, K_s); subsampling[s] (N_{s+1}, K_s). The input
        feature is the constant one per point (GeoTransformer's KITTI setting, input_dim
        channels), so the first convolution takes its occupancy form. Returns the 5 stage
        features, stage s: (N_s, D_s) float32."""
        influence = self.kernels[0](points[0], points[0], neighbors[0])
        first, residual = self.stem
        feats = residual(first.occupancy(influence), neighbors[0], influence)
        stage_feats = [feats]
        for s, (strided, expand, keep) in enumerate(self.stages, start=1):
            # The strided block convolves stage s-1 supports around stage-s queries with the
            # kernel of stage s-1 (the radius Pyramid.subsampling[s-1] was searched with).
            down = self.kernels[s - 1](points[s], points[s - 1], subsampling[s - 1])
            feats = strided(feats, subsampling[s - 1], down)
            influence = self.kernels[s](points[s], points[s], neighbors[s])
            feats = keep(expand(feats, neighbors[s], influence), neighbors[s], influence)
            stage_feats.append(feats)
        return stage_feats


class KPConvFPNDecoder(nn.Module):
    def __init__(self, model: ModelConfig):
        super().__init__()
        dims = model.encoder_dims()
        self.to_stage3 = UnaryBlock(model.coarse_dim + dims[3], dims[3], model.group_norm)
        self.to_stage2 = UnaryBlock(dims[3] + dims[2], dims[2], model.group_norm)
        self.to_stage1 = nn.Linear(dims[2] + dims[1], model.fine_dim)

    def forward(
        self,
        coarse_feats: torch.Tensor,
        stage_feats: list[torch.Tensor],
        upsampling: list[torch.Tensor],
    ) -> torch.Tensor:
        """coarse_feats (N_4, coarse_dim) attention output; stage_feats[s] (N_s, D_s);
        upsampling[s] (N_s,) nearest stage-(s+1) point. Returns (N_1, fine_dim) float32."""
        feats = coarse_feats
        for s, layer in ((3, self.to_stage3), (2, self.to_stage2), (FINE_STAGE, self.to_stage1)):
            feats = layer(torch.cat([gather_rows(feats, upsampling[s]), stage_feats[s]], dim=1))
        return feats
