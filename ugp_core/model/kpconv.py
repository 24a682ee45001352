"""Rigid kernel point convolution (KPConv, Thomas et al. 2019) as GeoTransformer uses it.

For a query q with neighbours x_h (indices into the supports, padded with the shadow index N):
    out(q) = 1/n_q * sum_h sum_k max(0, 1 - ||(x_h - q) - p_k|| / sigma) * f_h W_k
with K kernel points p_k, one weight matrix W_k (C_in, C_out) each, n_q = number of real
(non-shadow) neighbours of q (>= 1). The shadow neighbour sits at SHADOW_DISTANCE from every query
(so it has zero influence) and carries a zero feature row.

Kernel disposition (fixed, deterministic, no optimisation at start-up): one point at the centre and
K - 1 points on a Fibonacci sphere of radius KERNEL_SHELL_RATIO x radius. Original KPConv optimises
a repulsive layout whose outer points end up at about 2/3 of the radius; the Fibonacci layout is a
near-uniform spherical layout at the same shell radius, reproducible bit for bit across machines,
so exported and trained models always share the kernel.

Split: `KernelGeometry` turns (queries, supports, neighbour indices) into a NeighborInfluence: the
influences (M, H, K) and 1 / n_q (no parameters, no gradient needed); `KPConv` holds the weights
and applies them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

KERNEL_SHELL_RATIO = 2.0 / 3.0  # outer kernel points at this fraction of the KPConv radius
SHADOW_DISTANCE = 1e6  # m: the padding neighbour's coordinate, far outside any kernel


def kernel_points(kernel_size: int, radius: float) -> np.ndarray:
    """(kernel_size, 3) float32: the centre, then kernel_size - 1 Fibonacci-sphere points."""
    if kernel_size < 2:
        raise ValueError("KPConv needs at least the centre and one outer kernel point")
    num_shell = kernel_size - 1
    i = np.arange(num_shell, dtype=np.float64)
    z = 1.0 - 2.0 * (i + 0.5) / num_shell
    ring = np.sqrt(1.0 - z**2)
    phi = i * math.pi * (3.0 - math.sqrt(5.0))  # golden angle
    shell = np.stack([ring * np.cos(phi), ring * np.sin(phi), z], axis=1)
    points = np.concatenate([np.zeros((1, 3)), shell * KERNEL_SHELL_RATIO * radius], axis=0)
    return points.astype(np.float32)


def pad_with_shadow(values: torch.Tensor, fill: float) -> torch.Tensor:
    """(N, C) -> (N + 1, C): append the shadow row (index N) filled with `fill`."""
    return torch.cat([values, torch.full_like(values[:1], fill)], dim=0)


def gather_rows(values: torch.Tensor, indices: torch.Tensor) -> torch.Tensor:
    """values (N, C), indices (...) int64 in [0, N) -> (..., C).

    index_select rather than values[indices]: its backward is a row-wise index_add, several
    times faster on CPU than the accumulating index_put of advanced indexing."""
    return values.index_select(0, indices.reshape(-1)).reshape(*indices.shape, values.shape[1])


class NeighborInfluence(NamedTuple):
    """What one KernelGeometry pass gives every KPConv on a neighbour set.

    weights: (M, H, K) float32, max(0, 1 - ||(x_h - q) - p_k|| / sigma) (zero for the shadow);
    inverse_counts: (M, 1) float32, 1 / n_q (n_q = real neighbours of q, at least 1).
    """

    weights: torch.Tensor
    inverse_counts: torch.Tensor


class KernelGeometry(nn.Module):
    """The fixed kernel of one stage and the (learning-free) neighbour influences it induces.

    Every KPConv of a stage shares radius, sigma and kernel, so the influences of a neighbour set
    are computed once per forward and reused by all convolutions on that set.
    """

    def __init__(self, kernel_size: int, radius: float, sigma: float):
        super().__init__()
        self.radius, self.sigma = radius, sigma
        kernel = kernel_points(kernel_size, radius).astype(np.float64)
        self.register_buffer("kernel", torch.from_numpy(kernel.astype(np.float32)))
        # ||o - p||^2 / sigma^2 = [o, ||o||^2, 1] . [-2 p, 1, ||p||^2] / sigma^2: the squared
        # distances to all K kernel points are one (M H, 5) x (5, K) product (a plain MatMul is
        # twice as fast as the Gemm a bias would need in onnxruntime). Derived from the kernel,
        # so not persistent (checkpoints hold the kernel alone).
        projection = np.concatenate(
            [-2.0 * kernel.T, np.ones((1, kernel_size)), (kernel**2).sum(1)[None]]
        )
        self.register_buffer(
            "distance_projection",
            torch.from_numpy((projection / sigma**2).astype(np.float32)),
            persistent=False,
        )

    def forward(
        self, q_points: torch.Tensor, s_points: torch.Tensor, neighbor_indices: torch.Tensor
    ) -> NeighborInfluence:
        """q_points (M, 3), s_points (N, 3) float32, neighbor_indices (M, H) int64 (pad N) ->
        NeighborInfluence (weights (M, H, K), inverse_counts (M, 1))."""
        num_supports = s_points.shape[0]
        num_queries, num_neighbors = neighbor_indices.shape
        neighbors = gather_rows(pad_with_shadow(s_points, SHADOW_DISTANCE), neighbor_indices)
        # The same values as broadcasting (M, 1, 3), but onnxruntime's broadcasting Sub over a
        # last axis of 3 ran 1.3x slower than Expand + a plain Sub (stage 0 of the sample scan,
        # 1 thread; the count below as float32 instead of int64 is part of that gain).
        offsets = neighbors - q_points.unsqueeze(1).expand(num_queries, num_neighbors, 3)
        sq_norms = (offsets * offsets).sum(-1, keepdim=True)  # (M, H, 1)
        features = torch.cat([offsets, sq_norms, torch.ones_like(sq_norms)], dim=-1).reshape(-1, 5)
        scaled_sq_dist = features @ self.distance_projection
        # These (M, H, K) tensors are the encoder's largest: three elementwise passes after the
        # product. Clipping at 1 (distance sigma) is where the influence reaches 0, so
        # 1 - sqrt(clip(d^2 / sigma^2, 0, 1)) = max(0, 1 - d / sigma); the lower clip guards
        # the rounding below 0 of the expanded square.
        weights = 1.0 - scaled_sq_dist.clamp_(0.0, 1.0).sqrt_()
        # Counted in float32 (exact up to 2^24 neighbours): onnxruntime's int64 ReduceSum is slow.
        is_real = (neighbor_indices < num_supports).to(weights.dtype)
        num_real = is_real.sum(dim=1, keepdim=True).clamp(min=1.0)
        return NeighborInfluence(weights.reshape(num_queries, num_neighbors, -1), 1.0 / num_real)

    def extra_repr(self) -> str:
        return (
            f"kernel_size={self.kernel.shape[0]}, radius={self.radius:.3g}, sigma={self.sigma:.3g}"
        )


class KPConv(nn.Module):
    """Rigid KPConv layer: (N, C_in) support features -> (M, C_out) query features."""

    def __init__(self, in_dim: int, out_dim: int, kernel_size: int):
        super().__init__()
        self.in_dim, self.out_dim = in_dim, out_dim
        self.weights = nn.Parameter(torch.empty(kernel_size * in_dim, out_dim))
        # Fan-in of one output = K * C_in inputs (as a (K, C_in, C_out) tensor would get).
        nn.init.kaiming_uniform_(self.weights.T, a=math.sqrt(5))

    def forward(
        self, s_feats: torch.Tensor, neighbor_indices: torch.Tensor, influence: NeighborInfluence
    ) -> torch.Tensor:
        """s_feats (N, C_in) float32; neighbor_indices (M, H) int64 (pad N); influence from
        KernelGeometry on the same neighbours. Returns (M, C_out) float32."""
        neighbor_feats = gather_rows(
            pad_with_shadow(s_feats, 0.0), neighbor_indices
        )  # (M, H, C_in)
        weighted = influence.weights.transpose(1, 2) @ neighbor_feats  # (M, K, C_in)
        # The convolution is linear, so 1 / n_q applies to the (M, C_out) output, not to the
        # (M, H, K) influences.
        return (weighted.flatten(1) @ self.weights) * influence.inverse_counts

    def occupancy(self, influence: NeighborInfluence) -> torch.Tensor:
        """The convolution of all-one input features (M, C_out) float32: forward() of ones, without
        gathering them. Every input channel then sees sum_h influence, so the (M, K) influence
        sums meet the weights summed over C_in."""
        kernel_size = self.weights.shape[0] // self.in_dim
        weights = self.weights.reshape(kernel_size, self.in_dim, self.out_dim).sum(dim=1)
        return (influence.weights.sum(dim=1) @ weights) * influence.inverse_counts

    def extra_repr(self) -> str:
        return f"{self.in_dim}, {self.out_dim}, kernel_size={self.weights.shape[0] // self.in_dim}"
