"""The UGP network: KPConv-FPN + BEV branch -> fused superpoints -> (progressive) self-attention
-> normalised superpoint features, and a decoder from the attention output to dense features.

Per cloud (no cross-attention, the default): `encode` maps one cloud's preprocessed tensors to
(superpoint_feats (M, coarse_dim) unit rows, fine_feats (N_1, fine_dim)); the two clouds of a pair
never meet before matching. With the cross-attention ablation the clouds are coupled and only
`forward` (pairs) is available.
Training forward additionally runs the learnable optimal transport on the patches of the sampled
ground-truth superpoint pairs (batch.fine_node_corr), as GeoTransformer does.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from ugp_core.config import UGPConfig

from .attention import SuperpointAttention
from .backbone import KPConvFPNDecoder, KPConvFPNEncoder
from .bev_encoder import BEVEncoder
from .fine_matching import LearnableLogOptimalTransport, patch_scores
from .pair_batch import CloudTensors, PairBatch


@dataclass
class UGPOutput:
    src_superpoint_feats: torch.Tensor  # (M, coarse_dim) unit rows
    tgt_superpoint_feats: torch.Tensor  # (N, coarse_dim) unit rows
    src_fine_feats: torch.Tensor  # (N_1, fine_dim)
    tgt_fine_feats: torch.Tensor  # (M_1, fine_dim)
    fine_log_assignment: torch.Tensor  # (B, K+1, L+1) on batch.fine_node_corr patches


class UGP(nn.Module):
    def __init__(self, config: UGPConfig):
        super().__init__()
        self.config = config
        model = config.model
        self.encoder = KPConvFPNEncoder(model, config.preprocess.pyramid)
        self.bev_encoder = BEVEncoder(model.bev_stem_dim, model.bev_dims) if model.use_bev else None
        fused_dim = model.encoder_dims()[-1] + (model.bev_dims[-1] if model.use_bev else 0)
        self.attention = SuperpointAttention(fused_dim, model)
        self.decoder = KPConvFPNDecoder(model)
        self.optimal_transport = LearnableLogOptimalTransport(
            config.loss.sinkhorn_iterations, model.dustbin_init
        )

    @property
    def dustbin_score(self) -> float:
        """Learned Sinkhorn dustbin score (inference passes it to log_optimal_transport)."""
        return float(self.optimal_transport.dustbin.detach())

    def _backbone(self, points, neighbors, subsampling, bev_image, superpoint_bev_index):
        """Encoder stage features and the fused (M, fused_dim) superpoint features."""
        stage_feats = self.encoder(points, neighbors, subsampling)
        fused = stage_feats[-1]
        if self.bev_encoder is not None:
            fused = torch.cat([fused, self.bev_encoder(bev_image, superpoint_bev_index)], dim=1)
        return stage_feats, fused

    def _heads(self, coarse, stage_feats, upsampling):
        """Normalised superpoint features and the dense features decoded from them."""
        superpoint_feats = F.normalize(coarse, p=2, dim=1)
        return superpoint_feats, self.decoder(superpoint_feats, stage_feats, upsampling)

    def encode(
        self,
        points: list[torch.Tensor],
        neighbors: list[torch.Tensor],
        subsampling: list[torch.Tensor],
        upsampling: list[torch.Tensor],
        bev_image: torch.Tensor,
        superpoint_bev_index: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One cloud: points[s] (N_s, 3) float32, neighbors[s] (N_s, K_s), subsampling[s]
        (N_{s+1}, K_s), upsampling[s] (N_s,) int64, bev_image (H, W) float32,
        superpoint_bev_index (M, 2) int64 with M = N_4 >= angle_k + 1.
        Returns superpoint_feats (M, coarse_dim) unit rows, fine_feats (N_1, fine_dim)."""
        stage_feats, fused = self._backbone(
            points, neighbors, subsampling, bev_image, superpoint_bev_index
        )
        coarse = self.attention(fused, points[-1])
        return self._heads(coarse, stage_feats, upsampling)

    def _encode_cloud_backbone(self, cloud: CloudTensors):
        return self._backbone(
            cloud.points,
            cloud.neighbors,
            cloud.subsampling,
            cloud.bev_image,
            cloud.superpoint_bev_index,
        )

    def encode_pair(self, src: CloudTensors, tgt: CloudTensors):
        """((M, c), (N_1, f)), ((N, c), (M_1, f)) for both clouds; independent unless the config
        turns cross-attention on."""
        src_stages, src_fused = self._encode_cloud_backbone(src)
        tgt_stages, tgt_fused = self._encode_cloud_backbone(tgt)
        src_coarse, tgt_coarse = self.attention.forward_pair(
            src_fused, src.superpoints, tgt_fused, tgt.superpoints
        )
        return (
            self._heads(src_coarse, src_stages, src.upsampling),
            self._heads(tgt_coarse, tgt_stages, tgt.upsampling),
        )

    def forward(self, batch: PairBatch) -> UGPOutput:
        (src_sp, src_fine), (tgt_sp, tgt_fine) = self.encode_pair(batch.src, batch.tgt)
        src_nodes, tgt_nodes = batch.fine_node_corr[:, 0], batch.fine_node_corr[:, 1]
        scores = patch_scores(
            src_fine, tgt_fine, batch.src.knn_indices[src_nodes], batch.tgt.knn_indices[tgt_nodes]
        )
        log_assignment = self.optimal_transport(
            scores, batch.src.knn_masks[src_nodes], batch.tgt.knn_masks[tgt_nodes]
        )
        return UGPOutput(src_sp, tgt_sp, src_fine, tgt_fine, log_assignment)
