"""End-to-end registration through the torch model (the reference for the ONNX pipeline).

    preprocess_cloud (numpy) -> UGP.encode per cloud (torch, no grad) -> ugp_core.matching (numpy):
    superpoint_correspondences -> patch scores f_i . f_j / sqrt(d) -> log_optimal_transport with the
    learned dustbin -> extract_point_correspondences (mutual top-k) -> local_to_global_registration
Cross-attention models (ablation) encode the pair jointly; everything else is identical.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from ugp_core.config import UGPConfig
from ugp_core.matching import (
    Correspondences,
    LGRResult,
    extract_point_correspondences,
    local_to_global_registration,
    log_optimal_transport,
    superpoint_correspondences,
)
from ugp_core.preprocess import CloudInputs, preprocess_cloud

from .batch import cloud_tensors
from .ugp import UGP


@dataclass(frozen=True)
class TorchRegistration:
    transform: np.ndarray  # (4, 4) float64, tgt ~= T @ src
    lgr: LGRResult
    correspondences: Correspondences
    superpoint_pairs: np.ndarray  # (P, 2) int64 [src, tgt] superpoint correspondences used


def _patches(inputs: CloudInputs, fine_feats: np.ndarray, nodes: np.ndarray):
    """(P, K, 3) points, (P, K, d) features, (P, K) masks of the patches of `nodes` (P,)."""
    indices = inputs.partition.knn_indices[nodes]
    points = np.concatenate([inputs.fine_points, np.zeros((1, 3), np.float32)])[indices]
    feats = np.concatenate([fine_feats, np.zeros((1, fine_feats.shape[1]), np.float32)])[indices]
    return points, feats, inputs.partition.knn_masks[nodes]


@torch.no_grad()
def encode_inputs(model: UGP, src: CloudInputs, tgt: CloudInputs):
    """Superpoint and fine features (numpy float32) of both clouds: ((M,c), (N1,f)), ((N,c), (M1,f))."""
    (src_sp, src_fine), (tgt_sp, tgt_fine) = model.encode_pair(cloud_tensors(src), cloud_tensors(tgt))
    return (src_sp.numpy(), src_fine.numpy()), (tgt_sp.numpy(), tgt_fine.numpy())


def register_pair_torch_detailed(
    model: UGP, src_points: np.ndarray, tgt_points: np.ndarray, config: UGPConfig | None = None
) -> TorchRegistration:
    """src_points (N, 3), tgt_points (M, 3) float32 raw clouds; config defaults to model.config
    (its preprocess must match the one the model was trained with)."""
    config = model.config if config is None else config
    was_training = model.training
    model.eval()
    try:
        src = preprocess_cloud(src_points, config.preprocess)
        tgt = preprocess_cloud(tgt_points, config.preprocess)
        (src_sp, src_fine), (tgt_sp, tgt_fine) = encode_inputs(model, src, tgt)
    finally:
        model.train(was_training)
    m = config.matching
    src_nodes, tgt_nodes, _ = superpoint_correspondences(
        src_sp, tgt_sp, m.num_superpoint_correspondences, m.dual_normalization,
        src_masks=src.partition.node_masks, tgt_masks=tgt.partition.node_masks,
    )
    src_knn_points, src_knn_feats, src_knn_masks = _patches(src, src_fine, src_nodes)
    tgt_knn_points, tgt_knn_feats, tgt_knn_masks = _patches(tgt, tgt_fine, tgt_nodes)
    scores = src_knn_feats @ tgt_knn_feats.transpose(0, 2, 1) / math.sqrt(src_fine.shape[1])
    log_assignment = log_optimal_transport(
        scores, model.dustbin_score, m.sinkhorn_iterations, src_knn_masks, tgt_knn_masks
    )
    correspondences = extract_point_correspondences(
        src_knn_points, tgt_knn_points, src_knn_masks, tgt_knn_masks,
        np.exp(log_assignment[:, :-1, :-1]), k=m.topk, threshold=m.confidence_threshold,
        mutual=m.mutual,
    )
    lgr = local_to_global_registration(
        correspondences, m.acceptance_radius, m.min_patch_correspondences, m.lgr_refinement_steps
    )
    return TorchRegistration(
        transform=lgr.transform,
        lgr=lgr,
        correspondences=correspondences,
        superpoint_pairs=np.stack([src_nodes, tgt_nodes], axis=1),
    )


def register_pair_torch(
    model: UGP, src_points: np.ndarray, tgt_points: np.ndarray, config: UGPConfig | None = None
) -> np.ndarray:
    """(4, 4) float64 transform with tgt ~= T @ src (see register_pair_torch_detailed)."""
    return register_pair_torch_detailed(model, src_points, tgt_points, config).transform
