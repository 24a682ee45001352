"""numpy preprocessing outputs -> torch tensors for the model (one cloud, or one training pair).

`cloud_tensors` wraps a `ugp_core.preprocess.CloudInputs` without copying (torch.from_numpy);
`make_pair_batch` adds the transform and the numpy ground truth of `ugp_core.model.supervision`.
A batch is ONE pair: clouds have different sizes, and GeoTransformer trains the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ugp_core.model.supervision import PairSupervision
from ugp_core.preprocess import CloudInputs


@dataclass(frozen=True)
class CloudTensors:
    points: list[torch.Tensor]  # 5 x (N_s, 3) float32
    neighbors: list[torch.Tensor]  # 5 x (N_s, K_s) int64, pad N_s
    subsampling: list[torch.Tensor]  # 4 x (N_{s+1}, K_s) int64, pad N_s
    upsampling: list[torch.Tensor]  # 4 x (N_s,) int64
    bev_image: torch.Tensor  # (H, W) float32
    superpoint_bev_index: torch.Tensor  # (M, 2) int64 (u, v)
    knn_indices: torch.Tensor  # (M, K) int64 fine points of each superpoint patch, pad N_1
    knn_masks: torch.Tensor  # (M, K) bool

    @property
    def superpoints(self) -> torch.Tensor:
        return self.points[-1]

    @property
    def fine_points(self) -> torch.Tensor:
        return self.points[1]


def _tensor(array: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(array))


def cloud_tensors(inputs: CloudInputs) -> CloudTensors:
    pyramid = inputs.pyramid
    return CloudTensors(
        points=[_tensor(p.astype(np.float32, copy=False)) for p in pyramid.points],
        neighbors=[_tensor(n) for n in pyramid.neighbors],
        subsampling=[_tensor(s) for s in pyramid.subsampling],
        upsampling=[_tensor(u) for u in pyramid.upsampling],
        bev_image=_tensor(inputs.bev_image),
        superpoint_bev_index=_tensor(inputs.superpoint_bev_index),
        knn_indices=_tensor(inputs.partition.knn_indices),
        knn_masks=_tensor(inputs.partition.knn_masks),
    )


@dataclass(frozen=True)
class PairBatch:
    src: CloudTensors
    tgt: CloudTensors
    transform: torch.Tensor  # (4, 4) float32, tgt ~= T @ src
    node_corr_indices: torch.Tensor  # (C, 2) int64 [src, tgt] overlapping superpoint pairs
    node_corr_overlaps: torch.Tensor  # (C,) float32
    fine_node_corr: torch.Tensor  # (B, 2) int64 sampled positive pairs for point matching
    fine_point_matches: torch.Tensor  # (B, K, L) bool GT point pairs in those patches


def make_pair_batch(
    src: CloudInputs, tgt: CloudInputs, transform: np.ndarray, supervision: PairSupervision
) -> PairBatch:
    """transform (4, 4) float (tgt ~= T @ src); supervision from build_pair_supervision."""
    return PairBatch(
        src=cloud_tensors(src),
        tgt=cloud_tensors(tgt),
        transform=_tensor(np.asarray(transform, dtype=np.float32)),
        node_corr_indices=_tensor(supervision.node_corr_indices),
        node_corr_overlaps=_tensor(supervision.node_corr_overlaps),
        fine_node_corr=_tensor(supervision.fine_node_corr),
        fine_point_matches=_tensor(supervision.fine_point_matches),
    )
