"""End-to-end registration through the torch model (the reference for the ONNX pipeline).

    preprocess_cloud (numpy) -> UGP.encode_pair (torch, eval, no grad) -> the pipeline's numpy
    matching (ugp_core.pipeline.coarse_to_fine: superpoint_correspondences -> patch scores ->
    log_optimal_transport with the learned dustbin -> mutual top-k) -> LGR (or RANSAC)
Only the encoder differs from the served path (torch here, onnxruntime there), so comparing the
two checks the export. Cross-attention models (ablation) encode the pair jointly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch

from ugp_core.config import DEFAULT_ESTIMATOR, UGPConfig
from ugp_core.matching import Correspondences
from ugp_core.preprocess import CloudInputs, preprocess_cloud

if TYPE_CHECKING:
    from ugp_core.pipeline.encoding import Encoding

from .pair_batch import cloud_tensors
from .ugp import UGP


@dataclass(frozen=True)
class TorchRegistration:
    transform: np.ndarray  # (4, 4) float64, tgt ~= T @ src
    num_inliers: int  # correspondences within matching.acceptance_radius under `transform`
    correspondences: Correspondences
    superpoint_pairs: np.ndarray  # (P, 2) int64 [src, tgt] superpoint correspondences used
    src_inputs: CloudInputs  # the preprocessed clouds (for metrics such as PIR)
    tgt_inputs: CloudInputs


@torch.no_grad()
def encode_inputs(model: UGP, src: CloudInputs, tgt: CloudInputs) -> tuple[Encoding, Encoding]:
    """Both clouds' encodings (model switched to eval for the call)."""
    # ugp_core.pipeline's package imports onnxruntime; importing here keeps `import ugp_core.model`
    # working with the train extra alone.
    from ugp_core.pipeline.encoding import Encoding

    was_training = model.training
    model.eval()
    try:
        (src_sp, src_fine), (tgt_sp, tgt_fine) = model.encode_pair(
            cloud_tensors(src), cloud_tensors(tgt)
        )
    finally:
        model.train(was_training)
    return (
        Encoding.from_cloud_inputs(src, src_sp.numpy(), src_fine.numpy()),
        Encoding.from_cloud_inputs(tgt, tgt_sp.numpy(), tgt_fine.numpy()),
    )


def register_pair_torch_detailed(
    model: UGP,
    src_points: np.ndarray,
    tgt_points: np.ndarray,
    config: UGPConfig | None = None,
    estimator: str = DEFAULT_ESTIMATOR,
) -> TorchRegistration:
    """src_points (N, 3), tgt_points (M, 3) float32 raw clouds; config defaults to model.config
    (its preprocess must be the one the model was trained with); estimator "lgr", "ransac" or
    "sc2"."""
    from ugp_core.pipeline.coarse_to_fine import estimate_transform, match_encodings

    config = model.config if config is None else config
    src = preprocess_cloud(src_points, config.preprocess)
    tgt = preprocess_cloud(tgt_points, config.preprocess)
    src_encoding, tgt_encoding = encode_inputs(model, src, tgt)
    matches = match_encodings(src_encoding, tgt_encoding, config.matching, model.dustbin_score)
    transform, num_inliers = estimate_transform(matches.correspondences, estimator, config.matching)
    return TorchRegistration(
        transform=transform,
        num_inliers=num_inliers,
        correspondences=matches.correspondences,
        superpoint_pairs=np.stack([matches.src_nodes, matches.tgt_nodes], axis=1),
        src_inputs=src,
        tgt_inputs=tgt,
    )


def register_pair_torch(
    model: UGP, src_points: np.ndarray, tgt_points: np.ndarray, config: UGPConfig | None = None
) -> np.ndarray:
    """(4, 4) float64 transform with tgt ~= T @ src (see register_pair_torch_detailed)."""
    return register_pair_torch_detailed(model, src_points, tgt_points, config).transform
