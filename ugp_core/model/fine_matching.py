"""Training-time point matching: patch cost matrices and learnable log-domain optimal transport.

Cost of a superpoint pair's patches: C = F_src F_tgt^T / sqrt(fine_dim) (padding rows masked).
Sinkhorn with a dustbin row/column whose score alpha is learned (SuperGlue / GeoTransformer
LearnableLogOptimalTransport): marginals 1 for each real row/column, and (#cols, #rows) for the
dustbin row/column, all divided by (#rows + #cols); masked entries get -MASK_SCORE.
The result is the log assignment with the normalisation removed (so exp() is ~1 for a match), the
same convention as ugp_core.matching.log_optimal_transport.

Two evaluations of the same iteration. Log domain (GeoTransformer):
    u = log mu - logsumexp_j(S_ij + v_j),  v = log nu - logsumexp_i(S_ij + u_i).
Scaling domain, with K = exp(S - c) (c = the item's largest valid score), a = exp(u + c), b = exp(v):
    a = mu / (K b),  b = nu / (K^T a)
which is the same sequence of potentials (log a = u + c, log b = v) but costs two batched
matrix-vector products per iteration instead of two logsumexps, ~10x cheaper forward and backward
through 100 unrolled iterations. It needs every valid K entry representable in float32, so it is
used only when each item's valid scores span less than MAX_SCALING_SPREAD; otherwise (and always
under export, which sees no gradient) the log-domain loop runs.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from .kpconv import gather_rows, pad_with_shadow

MASK_SCORE = 1e12  # finite "-inf": keeps logsumexp of fully masked rows free of NaNs
MAX_SCALING_SPREAD = 60.0  # exp(-60) ~ 1e-26 stays a normal float32 after products with a, b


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
        rows = torch.cat([row_masks, row_masks.new_ones(batch, 1)], dim=1)  # True = valid
        cols = torch.cat([col_masks, col_masks.new_ones(batch, 1)], dim=1)
        valid = rows.unsqueeze(2) & cols.unsqueeze(1)
        dustbin_col = self.dustbin.expand(batch, m, 1)
        dustbin_row = self.dustbin.expand(batch, 1, n + 1)
        padded = torch.cat([torch.cat([scores, dustbin_col], dim=2), dustbin_row], dim=1)
        padded = padded.masked_fill(~valid, -MASK_SCORE)

        num_rows = row_masks.sum(1, dtype=scores.dtype)
        num_cols = col_masks.sum(1, dtype=scores.dtype)
        norm = -torch.log(num_rows + num_cols)  # (B,)
        log_mu = torch.cat([norm.unsqueeze(1).expand(batch, m), (torch.log(num_cols) + norm).unsqueeze(1)], 1)
        log_nu = torch.cat([norm.unsqueeze(1).expand(batch, n), (torch.log(num_rows) + norm).unsqueeze(1)], 1)
        log_mu = log_mu.masked_fill(~rows, -MASK_SCORE)
        log_nu = log_nu.masked_fill(~cols, -MASK_SCORE)

        if torch.is_grad_enabled() and self._scaling_is_safe(padded, valid):
            log_plan = self._scaling_sinkhorn(padded, valid, rows, cols, log_mu, log_nu)
        else:
            log_plan = self._log_sinkhorn(padded, log_mu, log_nu)
        return log_plan - norm.view(-1, 1, 1)

    def _log_sinkhorn(self, padded, log_mu, log_nu):
        u, v = torch.zeros_like(log_mu), torch.zeros_like(log_nu)
        for _ in range(self.num_iterations):
            u = log_mu - torch.logsumexp(padded + v.unsqueeze(1), dim=2)
            v = log_nu - torch.logsumexp(padded + u.unsqueeze(2), dim=1)
        return padded + u.unsqueeze(2) + v.unsqueeze(1)

    @staticmethod
    def _scaling_is_safe(padded: torch.Tensor, valid: torch.Tensor) -> bool:
        high = padded.detach().amax(dim=(1, 2))
        low = padded.detach().masked_fill(~valid, float("inf")).amin(dim=(1, 2))
        return bool(((high - low) < MAX_SCALING_SPREAD).all())

    def _scaling_sinkhorn(self, padded, valid, rows, cols, log_mu, log_nu):
        shift = padded.detach().amax(dim=(1, 2), keepdim=True)
        kernel = torch.exp(padded - shift) * valid  # masked entries exactly 0
        mu = torch.exp(log_mu) * rows
        nu = torch.exp(log_nu) * cols
        # Masked rows / columns get denominator 1 and mass 0, hence scaling 0 and no NaN.
        row_pad, col_pad = (~rows).to(padded.dtype), (~cols).to(padded.dtype)
        b = cols.to(padded.dtype)
        for _ in range(self.num_iterations):
            a = mu / ((kernel @ b.unsqueeze(2)).squeeze(2) + row_pad)
            b = nu / ((a.unsqueeze(1) @ kernel).squeeze(1) + col_pad)
        log_a = torch.log(torch.where(rows, a, torch.ones_like(a)))
        log_b = torch.log(torch.where(cols, b, torch.ones_like(b)))
        log_plan = (padded - shift) + log_a.unsqueeze(2) + log_b.unsqueeze(1)  # log(a K b)
        return log_plan.masked_fill(~valid, -MASK_SCORE)
