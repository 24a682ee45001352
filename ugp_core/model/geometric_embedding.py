"""GeoTransformer's geometric structure embedding r_ij of superpoint pairs (rotation invariant).

    r_ij = W_D g(d_ij / sigma_d) + max_x W_A g(angle_ijx / sigma_a)
d_ij = ||p_i - p_j||; angle_ijx = angle between (p_x - p_i) and (p_j - p_i) for the angle_k nearest
neighbours x of p_i; g = sinusoidal embedding (interleaved sin/cos, transformer style).

Cost. Evaluated literally, W_A g(.) is a (dim x dim) product for each of M^2 k triplets: 13 GFLOP
per cloud at M = 700, dim = 64, more than the rest of a training step. But x -> W g(x) is a curve
in R^dim of ONE scalar, so it is tabulated (one small product per forward) and looked up: the
distance is rounded to DISTANCE_BIN metres (at most MAX_DISTANCE, farther pairs get the last bin)
and the angle to pi / (ANGLE_BINS - 1) rad before embedding. The rounding (<= 2.5 cm, <= 0.05 deg)
is far below the superpoints' own positional noise (centroids of 4.8 m voxels); W gets the exact
gradients of what is computed, and the lookup is an ONNX Gather.
The projections carry no bias: r_ij only enters attention as q_i . r_ij W_R, and a bias constant
over j cancels in the softmax (GeoTransformer's biases there receive zero gradient).

Export notes: the angle is |atan2(||a x b||, a . b)|; for j = i the second vector is zero and
atan2(0, 0) is undefined in ONNX's decomposition, so the cosine is replaced by 1 there (angle 0);
the abs() removes the -pi that decomposition gives for collinear triplets (sin = +0, cos < 0).
The angle_k neighbours are a static-size topk (needs M >= angle_k + 1 superpoints).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from .kpconv import gather_rows

DISTANCE_BIN = 0.05  # m
MAX_DISTANCE = 409.6  # m: 8192 bins; two superpoints of one scan are never this far apart
ANGLE_BINS = 2048  # over [0, pi]


class SinusoidalEmbedding(nn.Module):
    """(...) float -> (..., dim) with [sin(x w_0), cos(x w_0), sin(x w_1), ...], w_f =
    10000^(-2f/dim)."""

    def __init__(self, dim: int):
        super().__init__()
        frequencies = torch.exp(
            torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim)
        )
        self.register_buffer("frequencies", frequencies)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        omegas = x.unsqueeze(-1) * self.frequencies  # (..., dim / 2)
        return torch.stack([torch.sin(omegas), torch.cos(omegas)], dim=-1).flatten(-2)


class _MaxOfRows(torch.autograd.Function):
    """out[i, j] = max_x table[bins[x, i, j]] (per channel), with a lean backward.

    Autograd of a chain of torch.maximum + index_select keeps k (M, M, dim) tensors and spends
    ~10 passes over them in the backward; here only the winning x (uint8) is kept and each
    table row receives the gradient of the entries it won, by one index_add per x."""

    @staticmethod
    def forward(ctx, table: torch.Tensor, bins: torch.Tensor) -> torch.Tensor:
        out = gather_rows(table, bins[0])
        winner = torch.zeros(out.shape, dtype=torch.uint8)
        for x in range(1, bins.shape[0]):
            candidate = gather_rows(table, bins[x])
            better = candidate > out
            out = torch.where(better, candidate, out)
            winner.masked_fill_(better, x)
        ctx.save_for_backward(bins, winner)
        ctx.table_rows = table.shape[0]
        return out

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        bins, winner = ctx.saved_tensors
        dim = grad.shape[-1]
        flat_grad = grad.reshape(-1, dim)
        flat_winner = winner.reshape(-1, dim)
        grad_table = grad.new_zeros(ctx.table_rows, dim)
        for x in range(bins.shape[0]):
            grad_table.index_add_(0, bins[x].reshape(-1), flat_grad * (flat_winner == x))
        return grad_table, None


def max_of_rows(table: torch.Tensor, bins: torch.Tensor) -> torch.Tensor:
    """table (G, dim), bins (k, ...) int64 -> (..., dim): max over x of table[bins[x]]."""
    if torch.is_grad_enabled() and table.requires_grad:
        return _MaxOfRows.apply(table, bins)
    out = gather_rows(table, bins[0])
    for x in range(1, bins.shape[0]):
        out = torch.maximum(out, gather_rows(table, bins[x]))
    return out


class TabulatedProjection(nn.Module):
    """Bin b -> W g(b * bin_size / scale) (bias-free linear of the sinusoidal embedding) from a
    table over all bins."""

    def __init__(self, dim: int, num_bins: int, bin_size: float, scale: float):
        super().__init__()
        self.embedding = SinusoidalEmbedding(dim)
        self.proj = nn.Linear(dim, dim, bias=False)
        self.register_buffer(
            "grid", torch.arange(num_bins, dtype=torch.float32) * (bin_size / scale)
        )

    def table(self) -> torch.Tensor:
        """(num_bins, dim) float32: W g(.) at every bin."""
        return self.proj(self.embedding(self.grid))

    def forward(self, bins: torch.Tensor) -> torch.Tensor:
        """bins (...) int64 in [0, num_bins) -> (..., dim) float32."""
        return gather_rows(self.table(), bins)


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
    # abs(): an identity in torch (sin >= 0), but ONNX's atan2 decomposition returns -pi for
    # (+0, cos < 0), which happens for collinear triplets of real scans.
    return torch.atan2(sin, cos).abs()


class GeometricStructureEmbedding(nn.Module):
    def __init__(self, dim: int, sigma_d: float, sigma_a_deg: float, angle_k: int):
        super().__init__()
        self.angle_k = angle_k
        num_distance_bins = round(MAX_DISTANCE / DISTANCE_BIN)
        self.distance_projection = TabulatedProjection(
            dim, num_distance_bins, DISTANCE_BIN, sigma_d
        )
        self.angle_bin = math.pi / (ANGLE_BINS - 1)
        self.angle_projection = TabulatedProjection(
            dim, ANGLE_BINS, self.angle_bin, math.radians(sigma_a_deg)
        )

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """points (M, 3) float32 superpoints -> (M, M, dim) float32 embeddings r_ij."""
        distances = pairwise_distances(points)
        max_bin = self.distance_projection.grid.shape[0] - 1
        distance_bins = torch.clamp(torch.round(distances / DISTANCE_BIN), max=max_bin).long()
        embedding = self.distance_projection(distance_bins)
        angle_bins = torch.round(triplet_angles(points, distances, self.angle_k) / self.angle_bin)
        angle_bins = (
            torch.clamp(angle_bins, max=ANGLE_BINS - 1).long().permute(2, 0, 1).contiguous()
        )
        # Max over the k reference neighbours, one at a time to keep the peak at (M, M, dim).
        return embedding + max_of_rows(self.angle_projection.table(), angle_bins)
