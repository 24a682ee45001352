"""Training-time point matching: patch cost matrices and learnable log-domain optimal transport.

Cost of a superpoint pair's patches: C = F_src F_tgt^T / sqrt(fine_dim) (padding rows masked).
Sinkhorn with a dustbin row/column whose score alpha is learned (SuperGlue / GeoTransformer
LearnableLogOptimalTransport): marginals 1 for each real row/column, and (#cols, #rows) for the
dustbin row/column, all divided by (#rows + #cols); masked entries get -MASK_SCORE.
The result is the log assignment with the normalisation removed (so exp() is ~1 for a match), the
same convention as ugp_core.matching.log_optimal_transport.

Two evaluations of the same iteration. Log domain (GeoTransformer):
    u = log mu - logsumexp_j(S_ij + v_j),  v = log nu - logsumexp_i(S_ij + u_i).
Scaling domain (training): after the first log-domain iteration (u0, v0), the potentials are
absorbed into the kernel K = exp(S + u0 + v0), i.e. the current transport plan, and the remaining
iterations update scalings a = exp(u - u0), b = exp(v - v0):
    a = mu / (K b),  b = nu / (K^T a).
That is the same sequence of potentials, but costs two batched matrix-vector products per
iteration instead of two logsumexps: ~6x cheaper forward and backward through 100 unrolled
iterations. Because K is already a plan, its row/column sums stay near the marginals and a, b near
1 for any score magnitude; as a guard, if a denominator (whose gradient goes as
1 / denominator^2) ever falls below DENOMINATOR_FLOOR, the result is discarded for the log-domain
loop. Without gradients (evaluation, export) the log-domain loop always runs.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from .kpconv import gather_rows, pad_with_shadow

MASK_SCORE = 1e12  # finite "-inf": keeps logsumexp of fully masked rows free of NaNs
DENOMINATOR_FLOOR = 1e-20  # below this, 1 / denominator^2 in the backward nears float32 overflow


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
        log_mu = torch.cat(
            [norm.unsqueeze(1).expand(batch, m), (torch.log(num_cols) + norm).unsqueeze(1)], 1
        )
        log_nu = torch.cat(
            [norm.unsqueeze(1).expand(batch, n), (torch.log(num_rows) + norm).unsqueeze(1)], 1
        )
        log_mu = log_mu.masked_fill(~rows, -MASK_SCORE)
        log_nu = log_nu.masked_fill(~cols, -MASK_SCORE)

        log_plan = None
        # B = 0 (a training pair whose clouds share no patch, e.g. thinned far fields 40 m apart)
        # takes the log-domain path, which is defined for empty batches.
        if torch.is_grad_enabled() and self.num_iterations > 1 and batch > 0:
            log_plan = self._scaling_sinkhorn(padded, valid, rows, cols, log_mu, log_nu)
        if log_plan is None:
            log_plan = self._log_sinkhorn(padded, log_mu, log_nu)
        return log_plan - norm.view(-1, 1, 1)

    def _log_sinkhorn(self, padded, log_mu, log_nu):
        u, v = torch.zeros_like(log_mu), torch.zeros_like(log_nu)
        for _ in range(self.num_iterations):
            u = log_mu - torch.logsumexp(padded + v.unsqueeze(1), dim=2)
            v = log_nu - torch.logsumexp(padded + u.unsqueeze(2), dim=1)
        return padded + u.unsqueeze(2) + v.unsqueeze(1)

    def _scaling_sinkhorn(self, padded, valid, rows, cols, log_mu, log_nu) -> torch.Tensor | None:
        """Absorbed scaling-domain iteration (module docstring); None if it left float32 range."""
        u = log_mu - torch.logsumexp(padded, dim=2)
        v = log_nu - torch.logsumexp(padded + u.unsqueeze(2), dim=1)
        log_kernel = padded + u.unsqueeze(2) + v.unsqueeze(1)
        kernel = torch.exp(log_kernel) * valid  # masked entries exactly 0
        mu = torch.exp(log_mu) * rows
        nu = torch.exp(log_nu) * cols
        # Masked rows / columns get denominator 1 and mass 0, hence scaling 0 and no NaN.
        row_pad, col_pad = (~rows).to(padded.dtype), (~cols).to(padded.dtype)
        b = cols.to(padded.dtype)
        a = rows.to(padded.dtype)
        smallest = torch.ones((), dtype=padded.dtype)
        for _ in range(self.num_iterations - 1):
            row_denominator = (kernel @ b.unsqueeze(2)).squeeze(2) + row_pad
            a = mu / row_denominator
            col_denominator = (a.unsqueeze(1) @ kernel).squeeze(1) + col_pad
            b = nu / col_denominator
            smallest = torch.minimum(
                smallest, torch.minimum(row_denominator.min(), col_denominator.min()).detach()
            )
        if not (
            bool(torch.isfinite(a).all() and torch.isfinite(b).all())
            and smallest > DENOMINATOR_FLOOR
        ):
            return None
        log_a = torch.log(torch.where(rows, a, torch.ones_like(a)))
        log_b = torch.log(torch.where(cols, b, torch.ones_like(b)))
        log_plan = log_kernel + log_a.unsqueeze(2) + log_b.unsqueeze(1)
        return log_plan.masked_fill(~valid, -MASK_SCORE)
