"""Superpoint attention: progressive self-attention (UGP) and the paper's ablations.

Self-attention with relative geometric position encoding (GeoTransformer RPE), per head h:
    e_ij = q_i (k_j + r_ij W_R)^T / sqrt(d_head),  z_i = sum_j softmax_j(e_ij) v_j
followed by a linear, residual + LayerNorm, and a feed-forward (d -> 2d -> d) residual + LayerNorm.

Progressive (UGP): layer k = 1..S only attends to keys with d_ij <= (k / S) * d_max(i),
d_max(i) = max_j d_ij (masked scores set to -inf before the softmax; j = i is always kept).
Ablations (ModelConfig): progressive=False -> every layer global; cross_attention=True -> after each
self-attention layer a GeoTransformer cross-attention layer (plain multi-head attention from one
cloud's superpoints to the other's), which couples the two clouds.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ugp_core.config import ModelConfig

from .geometric_embedding import GeometricStructureEmbedding, pairwise_distances


def progressive_masks(points: torch.Tensor, num_layers: int) -> torch.Tensor:
    """(M, 3) superpoints -> (S, M, M) bool, True where layer k (1-based) may attend:
    d_ij <= (k / S) * max_j d_ij."""
    distances = pairwise_distances(points)
    d_max = distances.max(dim=1, keepdim=True).values  # (M, 1)
    fractions = (
        torch.arange(1, num_layers + 1, dtype=points.dtype, device=points.device) / num_layers
    )
    return distances.unsqueeze(0) <= fractions.view(-1, 1, 1) * d_max.unsqueeze(0)


class FeedForward(nn.Module):
    """GeoTransformer AttentionOutput: x + W2 relu(W1 x) then LayerNorm."""

    def __init__(self, dim: int):
        super().__init__()
        self.expand = nn.Linear(dim, 2 * dim)
        self.squeeze = nn.Linear(2 * dim, dim)
        self.norm = nn.LayerNorm(dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x + self.squeeze(torch.relu(self.expand(x))))


class _MultiHead(nn.Module):
    def __init__(self, dim: int, num_heads: int):
        super().__init__()
        self.num_heads, self.head_dim = num_heads, dim // num_heads
        self.proj_q = nn.Linear(dim, dim)
        # No key bias: q_i . b is constant over the keys j and cancels in the softmax.
        self.proj_k = nn.Linear(dim, dim, bias=False)
        self.proj_v = nn.Linear(dim, dim)
        self.out = nn.Linear(dim, dim)
        self.norm = nn.LayerNorm(dim)
        self.feed_forward = FeedForward(dim)

    def heads(self, x: torch.Tensor) -> torch.Tensor:
        """(M, dim) -> (H, M, head_dim)."""
        return x.reshape(x.shape[0], self.num_heads, self.head_dim).transpose(0, 1)

    def finish(self, x: torch.Tensor, scores: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
        """Softmax over keys, weighted values, output projection, residual, feed-forward."""
        attended = torch.softmax(scores, dim=-1) @ values  # (H, M, head_dim)
        attended = attended.transpose(0, 1).reshape(x.shape[0], -1)
        return self.feed_forward(self.norm(x + self.out(attended)))


class RPESelfAttention(_MultiHead):
    """Self-attention with relative position scores q_i . (r_ij W_R).

    Computed as (W_R^T q_i) . r_ij: projecting each query to the embedding width costs
    O(M dim^2) instead of projecting all M^2 embeddings (O(M^2 dim^2)) and gives the same scores.
    W_R has no bias: it would add a term constant over j, which the softmax cancels.
    """

    def __init__(self, dim: int, num_heads: int):
        super().__init__(dim, num_heads)
        self.proj_r = nn.Linear(dim, dim, bias=False)

    def forward(
        self, x: torch.Tensor, embedding: torch.Tensor, mask: torch.Tensor | None
    ) -> torch.Tensor:
        """x (M, dim); embedding (M, M, dim) r_ij; mask (M, M) bool keep-mask or None (global).
        Returns (M, dim)."""
        q, k, v = self.heads(self.proj_q(x)), self.heads(self.proj_k(x)), self.heads(self.proj_v(x))
        w_r = self.proj_r.weight.reshape(self.num_heads, self.head_dim, -1)  # (H, head_dim, dim)
        q_r = (q @ w_r).transpose(0, 1)  # (M, H, dim)
        scores_r = (q_r @ embedding.transpose(1, 2)).transpose(0, 1)  # (H, M, M)
        scores = (q @ k.transpose(1, 2) + scores_r) / math.sqrt(self.head_dim)
        if mask is not None:
            scores = scores.masked_fill(~mask.unsqueeze(0), float("-inf"))
        return self.finish(x, scores, v)


class CrossAttention(_MultiHead):
    def forward(self, x: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        """x (M, dim) queries from one cloud, memory (N, dim) the other cloud. Returns (M, dim)."""
        q, k, v = (
            self.heads(self.proj_q(x)),
            self.heads(self.proj_k(memory)),
            self.heads(self.proj_v(memory)),
        )
        return self.finish(x, q @ k.transpose(1, 2) / math.sqrt(self.head_dim), v)


class SuperpointAttention(nn.Module):
    """Fused superpoint features (M, in_dim) -> (M, coarse_dim) (not yet normalised)."""

    def __init__(self, in_dim: int, model: ModelConfig):
        super().__init__()
        self.num_layers = model.num_attention_layers
        self.progressive = model.progressive
        self.in_proj = nn.Linear(in_dim, model.hidden_dim)
        self.embedding = GeometricStructureEmbedding(
            model.hidden_dim, model.sigma_d, model.sigma_a, model.angle_k
        )
        self.self_layers = nn.ModuleList(
            RPESelfAttention(model.hidden_dim, model.num_heads) for _ in range(self.num_layers)
        )
        self.cross_layers = nn.ModuleList(
            CrossAttention(model.hidden_dim, model.num_heads)
            for _ in range(self.num_layers if model.cross_attention else 0)
        )
        self.out_proj = nn.Linear(model.hidden_dim, model.coarse_dim)

    def _prepare(self, feats: torch.Tensor, points: torch.Tensor):
        masks = progressive_masks(points, self.num_layers) if self.progressive else None
        return self.in_proj(feats), self.embedding(points), masks

    def _self(self, layer: int, x, embedding, masks):
        return self.self_layers[layer](x, embedding, None if masks is None else masks[layer])

    def forward(self, feats: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        """One cloud on its own: feats (M, in_dim), points (M, 3) -> (M, coarse_dim)."""
        if len(self.cross_layers):
            raise RuntimeError("cross-attention couples the clouds: use forward_pair")
        x, embedding, masks = self._prepare(feats, points)
        for layer in range(self.num_layers):
            x = self._self(layer, x, embedding, masks)
        return self.out_proj(x)

    def forward_pair(self, src_feats, src_points, tgt_feats, tgt_points):
        """Both clouds (src (M, in_dim)/(M, 3), tgt (N, in_dim)/(N, 3)) -> ((M, c), (N, c)).
        Without cross-attention this is two independent `forward` calls."""
        if not len(self.cross_layers):
            return self(src_feats, src_points), self(tgt_feats, tgt_points)
        x, x_embedding, x_masks = self._prepare(src_feats, src_points)
        y, y_embedding, y_masks = self._prepare(tgt_feats, tgt_points)
        for layer in range(self.num_layers):
            x = self._self(layer, x, x_embedding, x_masks)
            y = self._self(layer, y, y_embedding, y_masks)
            cross = self.cross_layers[layer]
            # GeoTransformer (parallel=False): the target reads the already-updated source.
            x = cross(x, y)
            y = cross(y, x)
        return self.out_proj(x), self.out_proj(y)
