"""GeoTransformer's training losses: overlap-aware circle loss on superpoints + point matching NLL.

Coarse (superpoints), feature distance d_ij = ||h_i - h_j|| of unit features:
    positives: overlap_ij > positive_overlap, weight  w+ = max(0, d_ij - pos_optimal) sqrt(overlap)
    negatives: overlap_ij == 0,               weight  w- = max(0, neg_optimal - d_ij)
    row i: softplus(logsumexp_j g (d_ij - pos_margin) w+
                    + logsumexp_j g (neg_margin - d_ij) w-) / g
    (g = log_scale; weights are detached), same per column; loss = (mean over rows with both
    positives and negatives + same over columns) / 2.
Fine: -mean of the log assignment over the GT labels: GT point pairs (< matching_radius) inside
the sampled patch pairs, plus the dustbin for real rows / columns without any GT partner.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ugp_core.config import LossConfig

from .pair_batch import PairBatch
from .ugp import UGPOutput

_MASK_OFFSET = 1e5  # pushes masked entries out of the circle-loss logsumexp (GeoTransformer)
_SQRT_EPS = 1e-12  # keeps d/dx sqrt finite for identical features


def feature_distances(src: torch.Tensor, tgt: torch.Tensor) -> torch.Tensor:
    """(M, d), (N, d) unit rows -> (M, N) Euclidean distances."""
    return torch.sqrt(torch.clamp(2.0 - 2.0 * src @ tgt.T, min=0.0) + _SQRT_EPS)


class OverlapCircleLoss(nn.Module):
    def __init__(self, config: LossConfig):
        super().__init__()
        self.config = config

    def forward(
        self,
        src_feats: torch.Tensor,
        tgt_feats: torch.Tensor,
        node_corr_indices: torch.Tensor,
        node_corr_overlaps: torch.Tensor,
    ) -> torch.Tensor:
        """src_feats (M, d), tgt_feats (N, d) unit rows; node_corr_indices (C, 2) [src, tgt],
        node_corr_overlaps (C,). Returns a scalar."""
        c = self.config
        dists = feature_distances(src_feats, tgt_feats)
        overlaps = torch.zeros_like(dists).index_put(
            (node_corr_indices[:, 0], node_corr_indices[:, 1]), node_corr_overlaps
        )
        pos = overlaps > c.positive_overlap
        neg = overlaps == 0
        pos_weights = torch.clamp(dists - _MASK_OFFSET * (~pos) - c.positive_optimal, min=0.0)
        pos_weights = (pos_weights * torch.sqrt(overlaps)).detach()
        neg_weights = torch.clamp(
            c.negative_optimal - (dists + _MASK_OFFSET * (~neg)), min=0.0
        ).detach()
        pos_logits = c.log_scale * (dists - c.positive_margin) * pos_weights
        neg_logits = c.log_scale * (c.negative_margin - dists) * neg_weights
        losses = []
        for dim in (1, 0):
            valid = (pos.sum(dim) > 0) & (neg.sum(dim) > 0)
            per_line = (
                F.softplus(
                    torch.logsumexp(pos_logits, dim=dim) + torch.logsumexp(neg_logits, dim=dim)
                )
                / c.log_scale
            )
            losses.append(per_line[valid].mean() if bool(valid.any()) else dists.sum() * 0.0)
        return (losses[0] + losses[1]) / 2


def point_matching_labels(matches: torch.Tensor, src_masks: torch.Tensor, tgt_masks: torch.Tensor):
    """matches (B, K, L) bool GT pairs; masks (B, K), (B, L) real points -> (B, K+1, L+1) bool
    labels with unmatched real rows / columns sent to the dustbin."""
    unmatched_rows = (matches.sum(2) == 0) & src_masks
    unmatched_cols = (matches.sum(1) == 0) & tgt_masks
    top = torch.cat([matches, unmatched_rows.unsqueeze(2)], dim=2)
    bottom = torch.cat([unmatched_cols, unmatched_cols.new_zeros(len(matches), 1)], dim=1)
    return torch.cat([top, bottom.unsqueeze(1)], dim=1)


class UGPLoss(nn.Module):
    def __init__(self, config: LossConfig):
        super().__init__()
        self.config = config
        self.coarse = OverlapCircleLoss(config)

    def forward(self, output: UGPOutput, batch: PairBatch) -> dict[str, torch.Tensor]:
        """Returns {"loss", "coarse_loss", "fine_loss"} scalars; backpropagate "loss"."""
        coarse = self.coarse(
            output.src_superpoint_feats,
            output.tgt_superpoint_feats,
            batch.node_corr_indices,
            batch.node_corr_overlaps,
        )
        src_nodes, tgt_nodes = batch.fine_node_corr[:, 0], batch.fine_node_corr[:, 1]
        labels = point_matching_labels(
            batch.fine_point_matches, batch.src.knn_masks[src_nodes], batch.tgt.knn_masks[tgt_nodes]
        )
        if bool(labels.any()):
            fine = -output.fine_log_assignment[labels].mean()
        else:  # no positive superpoint pair in this pair: nothing to supervise at the fine level
            fine = output.fine_log_assignment.sum() * 0.0
        total = self.config.coarse_weight * coarse + self.config.fine_weight * fine
        return {"loss": total, "coarse_loss": coarse.detach(), "fine_loss": fine.detach()}
