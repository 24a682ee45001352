"""Training-time point matching: patch cost matrices and learnable log-domain optimal transport.

Cost of a superpoint pair's patches: C = F_src F_tgt^T / sqrt(fine_dim) (padding rows masked).
Sinkhorn with a dustbin row/column whose score alpha is learned (SuperGlue / GeoTransformer
LearnableLogOptimalTransport): marginals 1 for each real row/column, and (#cols, #rows) for the
dustbin row/column, all divided by (#rows + #cols); masked entries get -MASK_SCORE.
The result is the log assignment with the normalisation removed (so exp() is ~1 for a match), the
same convention as ugp_core.matching.log_optimal_transport.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from .kpconv import gather_rows, pad_with_shadow

MASK_SCORE = 1e12  # finite "-inf": keeps logsumexp of fully masked rows free of NaNs


def patch_scores(
    src_fine_feats: torch.Tensor,
    tgt_fine_feats: torch.Tensor,
    src_knn_indices: torch.Tensor,
    tgt_knn_indices: torch.Tensor,
) -> torch.Tensor:
    """src_fine_feats (N1, d), tgt_fine_feats (M1, d); knn indices (B, K) / (B, L) into them, pad
    = N1 / M1. Returns (B, K, L) float32 scores f_i . f_j / sqrt(d) (padding rows are zeros)."""
    src = gather_rows(pad_with_shadow(src_fine_feats, 0.0), src_knn_indices)
    tgt = gather_rows(pad_with_shadow(tgt_fine_feats, 0.0), tgt_knn_indices)
    return src @ tgt.transpose(1, 2) / math.sqrt(src_fine_feats.shape[1])


class LearnableLogOptimalTransport(nn.Module):
    def __init__(self, num_iterations: int, dustbin_init: float):
        super().__init__()
        self.num_iterations = num_iterations
        self.dustbin = nn.Parameter(torch.tensor(float(dustbin_init)))

    def forward(
        self, scores: torch.Tensor, row_masks: torch.Tensor, col_masks: torch.Tensor
    ) -> torch.Tensor:
        """scores (B, m, n) float32, row_masks (B, m), col_masks (B, n) bool (True = real).
        Returns (B, m+1, n+1) float32 log assignment, last row/column = dustbin."""
        batch, m, n = scores.shape
        padded_rows = torch.cat([~row_masks, row_masks.new_zeros(batch, 1)], dim=1)  # True = masked
        padded_cols = torch.cat([~col_masks, col_masks.new_zeros(batch, 1)], dim=1)
        dustbin_col = self.dustbin.expand(batch, m, 1)
        dustbin_row = self.dustbin.expand(batch, 1, n + 1)
        padded = torch.cat([torch.cat([scores, dustbin_col], dim=2), dustbin_row], dim=1)
        padded = padded.masked_fill(padded_rows.unsqueeze(2) | padded_cols.unsqueeze(1), -MASK_SCORE)

        num_rows = row_masks.sum(1, dtype=scores.dtype)
        num_cols = col_masks.sum(1, dtype=scores.dtype)
        norm = -torch.log(num_rows + num_cols)  # (B,)
        log_mu = torch.cat([norm.unsqueeze(1).expand(batch, m), (torch.log(num_cols) + norm).unsqueeze(1)], 1)
        log_nu = torch.cat([norm.unsqueeze(1).expand(batch, n), (torch.log(num_rows) + norm).unsqueeze(1)], 1)
        log_mu = log_mu.masked_fill(padded_rows, -MASK_SCORE)
        log_nu = log_nu.masked_fill(padded_cols, -MASK_SCORE)

        u, v = torch.zeros_like(log_mu), torch.zeros_like(log_nu)
        for _ in range(self.num_iterations):
            u = log_mu - torch.logsumexp(padded + v.unsqueeze(1), dim=2)
            v = log_nu - torch.logsumexp(padded + u.unsqueeze(2), dim=1)
        return padded + u.unsqueeze(2) + v.unsqueeze(1) - norm.view(-1, 1, 1)
