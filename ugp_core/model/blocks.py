"""KPConv-FPN building blocks (GeoTransformer's KITTI backbone blocks).

Features are (N, C) per cloud; GroupNorm normalises over all points of the cloud (GeoTransformer
reshapes to (1, C, N) the same way). Activations are LeakyReLU(0.1). Convolution blocks take the
neighbour indices and the NeighborInfluence that KernelGeometry computed for them.
"""

from __future__ import annotations

import torch
from torch import nn

from .kpconv import KPConv, gather_rows, pad_with_shadow

LEAKY_SLOPE = 0.1


class PointGroupNorm(nn.Module):
    """GroupNorm of (N, C) point features, statistics over all N points."""

    def __init__(self, num_groups: int, channels: int):
        super().__init__()
        self.norm = nn.GroupNorm(num_groups, channels)

    def forward(self, feats: torch.Tensor) -> torch.Tensor:
        return self.norm(feats.T.unsqueeze(0)).squeeze(0).T


class UnaryBlock(nn.Module):
    """Linear -> GroupNorm -> (LeakyReLU): (N, C_in) -> (N, C_out)."""

    def __init__(self, in_dim: int, out_dim: int, group_norm: int, has_relu: bool = True):
        super().__init__()
        self.linear = nn.Linear(in_dim, out_dim)
        self.norm = PointGroupNorm(group_norm, out_dim)
        self.activation = nn.LeakyReLU(LEAKY_SLOPE) if has_relu else nn.Identity()

    def forward(self, feats: torch.Tensor) -> torch.Tensor:
        return self.activation(self.norm(self.linear(feats)))


class ConvBlock(nn.Module):
    """KPConv -> GroupNorm -> LeakyReLU."""

    def __init__(self, in_dim: int, out_dim: int, kernel_size: int, group_norm: int):
        super().__init__()
        self.conv = KPConv(in_dim, out_dim, kernel_size)
        self.norm = PointGroupNorm(group_norm, out_dim)
        self.activation = nn.LeakyReLU(LEAKY_SLOPE)

    def forward(self, s_feats, neighbor_indices, influence):
        """s_feats (N, C_in); neighbor_indices (M, H); influence on them -> (M, C_out)."""
        return self.activation(self.norm(self.conv(s_feats, neighbor_indices, influence)))

    def occupancy(self, influence):
        """forward() of all-one input features (KPConv.occupancy) -> (M, C_out)."""
        return self.activation(self.norm(self.conv.occupancy(influence)))


def neighbor_maxpool(feats: torch.Tensor, neighbor_indices: torch.Tensor) -> torch.Tensor:
    """(N, C) support features, (M, H) indices (pad N) -> (M, C) max over the neighbours; the
    shadow row is zero, as in GeoTransformer's maxpool shortcut."""
    return gather_rows(pad_with_shadow(feats, 0.0), neighbor_indices).max(dim=1).values


class ResidualBlock(nn.Module):
    """Bottleneck KPConv residual block; `strided` blocks move features to the next (coarser)
    stage, with a neighbour max-pool on the shortcut."""

    def __init__(
        self, in_dim: int, out_dim: int, kernel_size: int, group_norm: int, strided: bool = False
    ):
        super().__init__()
        mid_dim = out_dim // 4
        self.strided = strided
        self.unary1 = (
            UnaryBlock(in_dim, mid_dim, group_norm) if in_dim != mid_dim else nn.Identity()
        )
        self.conv = KPConv(mid_dim, mid_dim, kernel_size)
        self.norm_conv = PointGroupNorm(group_norm, mid_dim)
        self.unary2 = UnaryBlock(mid_dim, out_dim, group_norm, has_relu=False)
        self.shortcut = (
            UnaryBlock(in_dim, out_dim, group_norm, has_relu=False)
            if in_dim != out_dim
            else nn.Identity()
        )
        self.activation = nn.LeakyReLU(LEAKY_SLOPE)

    def forward(self, s_feats, neighbor_indices, influence):
        """s_feats (N, C_in); neighbor_indices (M, H) into the N supports (M = N unless strided);
        influence on those neighbours. Returns (M, C_out)."""
        x = self.unary1(s_feats)
        x = self.activation(self.norm_conv(self.conv(x, neighbor_indices, influence)))
        x = self.unary2(x)
        shortcut = neighbor_maxpool(s_feats, neighbor_indices) if self.strided else s_feats
        return self.activation(x + self.shortcut(shortcut))
