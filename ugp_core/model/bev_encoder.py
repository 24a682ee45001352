"""BEV branch: occupancy image -> ResNet-like CNN -> one patch feature per superpoint.

    stem:     Conv3x3(1 -> bev_stem_dim) + InstanceNorm + ReLU at full resolution
    stage i:  MaxPool2d(2) then a basic residual block (two Conv3x3 + InstanceNorm, 1x1 projection
              shortcut when the width changes), i = 1..beta with beta = len(bev_dims)
so the output map is (bev_dims[-1], H / 2^beta, W / 2^beta) and a superpoint at pixel (u, v) reads
patch (u >> beta, v >> beta) (ugp_core.geometry.bev_patch_index). Pooling before each block rather
than after keeps the residual blocks off the full 512 x 512 grid (4x less compute on CPU); the
stem still sees every pixel.
InstanceNorm (affine) rather than BatchNorm: batches hold one pair, and per-image statistics do not
depend on how many other images share a batch.
"""

from __future__ import annotations

import torch
from torch import nn


def _conv_norm(in_dim: int, out_dim: int, kernel: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(in_dim, out_dim, kernel, padding=kernel // 2, bias=False),
        nn.InstanceNorm2d(out_dim, affine=True),
    )


class BasicResidualBlock(nn.Module):
    def __init__(self, in_dim: int, out_dim: int):
        super().__init__()
        self.conv1 = _conv_norm(in_dim, out_dim, 3)
        self.conv2 = _conv_norm(out_dim, out_dim, 3)
        self.shortcut = _conv_norm(in_dim, out_dim, 1) if in_dim != out_dim else nn.Identity()
        self.activation = nn.ReLU()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.activation(self.conv2(self.activation(self.conv1(x))) + self.shortcut(x))


class BEVEncoder(nn.Module):
    def __init__(self, stem_dim: int, dims: tuple[int, ...]):
        super().__init__()
        self.stem = nn.Sequential(_conv_norm(1, stem_dim, 3), nn.ReLU())
        widths = (stem_dim, *dims)
        self.stages = nn.ModuleList(
            nn.Sequential(nn.MaxPool2d(2), BasicResidualBlock(widths[i], widths[i + 1]))
            for i in range(len(dims))
        )
        self.out_dim = dims[-1]

    def forward(self, image: torch.Tensor, patch_index: torch.Tensor) -> torch.Tensor:
        """image (H, W) float32 occupancy; patch_index (M, 2) int64 (u, v) into the output map.
        Returns (M, out_dim) float32 patch features of the M superpoints."""
        x = self.stem(image.unsqueeze(0).unsqueeze(0))
        for stage in self.stages:
            x = stage(x)
        feature_map = x.squeeze(0)  # (C, H', W'); row = v, column = u
        width = feature_map.shape[2]
        flat_index = patch_index[:, 1] * width + patch_index[:, 0]
        return feature_map.flatten(1).index_select(1, flat_index).T
