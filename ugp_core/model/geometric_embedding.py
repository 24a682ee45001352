"""GeoTransformer's geometric structure embedding r_ij of superpoint pairs (rotation invariant).

    r_ij = W_D g(d_ij / sigma_d) + max_x W_A g(angle_ijx / sigma_a)
d_ij = ||p_i - p_j||; angle_ijx = angle between (p_x - p_i) and (p_j - p_i) for the angle_k nearest
neighbours x of p_i; g = sinusoidal embedding (interleaved sin/cos, transformer style).

Cost. Evaluated literally, W_A g(.) is a (dim x dim) product for each of M^2 k triplets: 13 GFLOP
per cloud at M = 700, dim = 64, more than the rest of a training step. But x -> W g(x) is a smooth
curve in R^dim of ONE scalar (its fastest frequency is 1 rad per unit), so it is tabulated at
TABLE_SIZE points over [0, x_max] (one small product) and read by linear interpolation: cost
O(M^2 k dim), the same values up to the interpolation error h^2 / 8 relative to the table's scale
(h = x_max / (TABLE_SIZE - 1): ~5e-6 for angles, which span 12 units, ~1e-4 for distances up to
240 m = 50 units), and W gets the gradients of exactly what is computed.
The projections carry no bias: r_ij only enters attention as q_i . r_ij W_R, and a bias constant
over j cancels in the softmax (GeoTransformer's biases there receive zero gradient).

Export notes: the angle is atan2(||a x b||, a . b); for j = i the second vector is zero and
atan2(0, 0) is undefined in ONNX's decomposition, so the cosine is replaced by 1 there (angle 0).
The angle_k neighbours are a static-size topk (needs M >= angle_k + 1 superpoints).
"""

from __future__ import annotations

import math

import torch
from torch import nn

TABLE_SIZE = 2048


class SinusoidalEmbedding(nn.Module):
    """(...) float -> (..., dim) with [sin(x w_0), cos(x w_0), sin(x w_1), ...], w_f = 10000^(-2f/dim)."""

    def __init__(self, dim: int):
        super().__init__()
        frequencies = torch.exp(
            torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim)
        )
        self.register_buffer("frequencies", frequencies)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        omegas = x.unsqueeze(-1) * self.frequencies  # (..., dim / 2)
        return torch.stack([torch.sin(omegas), torch.cos(omegas)], dim=-1).flatten(-2)


class TabulatedProjection(nn.Module):
    """x -> W g(x) (bias-free linear of the sinusoidal embedding) by table interpolation."""

    def __init__(self, dim: int):
        super().__init__()
        self.embedding = SinusoidalEmbedding(dim)
        self.proj = nn.Linear(dim, dim, bias=False)

    def forward(self, x: torch.Tensor, x_max: torch.Tensor) -> torch.Tensor:
        """x (...) float >= 0, x_max () float >= max(x) -> (..., dim)."""
        step = torch.clamp(x_max, min=1e-6) / (TABLE_SIZE - 1)
        grid = torch.arange(TABLE_SIZE, dtype=x.dtype, device=x.device) * step
        table = self.proj(self.embedding(grid))  # (TABLE_SIZE, dim)
        position = x / step
        lower = torch.clamp(torch.floor(position), max=TABLE_SIZE - 2)
        fraction = (position - lower).unsqueeze(-1)
        lower = lower.long()
        return table[lower] * (1.0 - fraction) + table[lower + 1] * fraction


def pairwise_distances(points: torch.Tensor) -> torch.Tensor:
    """(M, 3) -> (M, M) Euclidean distances (exact zeros on the diagonal)."""
    diff = points.unsqueeze(1) - points.unsqueeze(0)
    return torch.sqrt(diff.pow(2).sum(-1))


def triplet_angles(points: torch.Tensor, distances: torch.Tensor, k: int) -> torch.Tensor:
    """(M, 3) points, (M, M) distances -> (M, M, k) angles (rad, [0, pi]) between p_x - p_i
    (x = the k nearest neighbours of i) and p_j - p_i."""
    knn = distances.topk(k + 1, dim=1, largest=False).indices[:, 1:]  # drop i itself
    ref = points[knn] - points.unsqueeze(1)  # (M, k, 3)
    anchor = points.unsqueeze(0) - points.unsqueeze(1)  # (M, M, 3): p_j - p_i
    cos = anchor @ ref.transpose(1, 2)  # (M, M, k)
    sq_norms = anchor.pow(2).sum(-1, keepdim=True) * ref.pow(2).sum(-1).unsqueeze(1)
    # |a x b|^2 = |a|^2 |b|^2 - (a.b)^2 (no (M, M, k, 3) cross-product tensor).
    sin = torch.sqrt(torch.clamp(sq_norms - cos.pow(2), min=0.0))
    cos = torch.where((sin == 0) & (cos == 0), torch.ones_like(cos), cos)
    return torch.atan2(sin, cos)


class GeometricStructureEmbedding(nn.Module):
    def __init__(self, dim: int, sigma_d: float, sigma_a_deg: float, angle_k: int):
        super().__init__()
        self.sigma_d = sigma_d
        self.angle_factor = 180.0 / (sigma_a_deg * math.pi)  # radians -> units of sigma_a
        self.angle_k = angle_k
        self.distance_projection = TabulatedProjection(dim)
        self.angle_projection = TabulatedProjection(dim)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """points (M, 3) float32 superpoints -> (M, M, dim) float32 embeddings r_ij."""
        distances = pairwise_distances(points)
        scaled = distances / self.sigma_d
        embedding = self.distance_projection(scaled, scaled.max())
        angles = triplet_angles(points, distances, self.angle_k) * self.angle_factor
        angle_max = torch.tensor(math.pi * self.angle_factor, dtype=points.dtype)
        # Max over the k reference neighbours, one at a time to keep the peak at (M, M, dim).
        reduced = self.angle_projection(angles[:, :, 0], angle_max)
        for x in range(1, self.angle_k):
            reduced = torch.maximum(reduced, self.angle_projection(angles[:, :, x], angle_max))
        return embedding + reduced
