"""ONNX-vs-torch parity on real preprocessed clouds: the gate every export must pass.

For each cloud: max |onnx - torch| of the superpoint and fine features (PARITY_TOLERANCE). For each
consecutive pair of clouds: the superpoint correspondences (ugp_core.matching top-k, the
model's matching config) computed from ONNX features equal those from torch features, in order.
The ONNX side runs through the pipeline's own OnnxEncoder (same session options as production).
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from ugp_core.matching import superpoint_correspondences
from ugp_core.model import UGP, CloudEncoder, encoder_arrays
from ugp_core.pipeline.onnx_encoder import OnnxEncoder
from ugp_core.preprocess import CloudInputs, preprocess_cloud

PARITY_TOLERANCE = 1e-4  # max abs feature difference allowed


class ParityError(RuntimeError):
    """The exported graph does not reproduce the torch model."""


@dataclass(frozen=True)
class CloudParity:
    name: str
    num_points: list[int]  # per pyramid stage
    superpoint_max_abs: float
    fine_max_abs: float


@dataclass(frozen=True)
class PairParity:
    source: str
    target: str
    num_correspondences: int
    identical: bool  # same (src, tgt) superpoint indices in the same order


@dataclass(frozen=True)
class ParityReport:
    clouds: list[CloudParity] = field(default_factory=list)
    pairs: list[PairParity] = field(default_factory=list)
    tolerance: float = PARITY_TOLERANCE

    @property
    def max_abs(self) -> float:
        return max(max(c.superpoint_max_abs, c.fine_max_abs) for c in self.clouds)

    @property
    def passed(self) -> bool:
        return self.max_abs <= self.tolerance and all(p.identical for p in self.pairs)

    def to_dict(self) -> dict:
        return {**asdict(self), "max_abs": self.max_abs, "passed": self.passed}

    def summary(self) -> str:
        lines = [
            f"  {c.name}: points/stage {c.num_points}, max|d| superpoint {c.superpoint_max_abs:.2e}, "
            f"fine {c.fine_max_abs:.2e}"
            for c in self.clouds
        ]
        lines += [
            f"  top-{p.num_correspondences} superpoint matches {p.source}->{p.target}: "
            f"{'identical' if p.identical else 'DIFFERENT'}"
            for p in self.pairs
        ]
        return "\n".join(lines)


@torch.no_grad()
def _torch_features(model: UGP, inputs: CloudInputs) -> tuple[np.ndarray, np.ndarray]:
    superpoint, fine = CloudEncoder(model).eval()(*(torch.from_numpy(a) for a in encoder_arrays(inputs)))
    return superpoint.numpy(), fine.numpy()


def check_parity(
    model: UGP, onnx_path: str | os.PathLike, clouds: list[tuple[str, np.ndarray]]
) -> ParityReport:
    """model: the torch model that was exported (eval mode); onnx_path: its export (with
    metadata); clouds: >= 2 (name, (N, 3) float32) raw clouds of different sizes."""
    if len(clouds) < 2:
        raise ValueError("parity needs at least two clouds")
    model.eval()
    config = model.config
    encoder = OnnxEncoder(onnx_path)
    results = []
    report = ParityReport()
    for name, points in clouds:
        inputs = preprocess_cloud(points, config.preprocess)
        onnx_features = encoder.run(inputs)
        torch_features = _torch_features(model, inputs)
        results.append((name, inputs, onnx_features, torch_features))
        report.clouds.append(
            CloudParity(
                name=name,
                num_points=[int(p.shape[0]) for p in inputs.pyramid.points],
                superpoint_max_abs=float(np.abs(onnx_features[0] - torch_features[0]).max()),
                fine_max_abs=float(np.abs(onnx_features[1] - torch_features[1]).max()),
            )
        )
    if len({tuple(c.num_points) for c in report.clouds}) < 2:
        raise ValueError("parity clouds must differ in size")
    matching = config.matching

    def top_k(src: CloudInputs, tgt: CloudInputs, src_features: np.ndarray, tgt_features: np.ndarray):
        return superpoint_correspondences(
            src_features,
            tgt_features,
            matching.num_superpoint_correspondences,
            matching.dual_normalization,
            src.partition.node_masks,
            tgt.partition.node_masks,
        )[:2]

    for (src_name, src, src_onnx, src_torch), (tgt_name, tgt, tgt_onnx, tgt_torch) in zip(
        results, results[1:], strict=False
    ):
        onnx_pairs = top_k(src, tgt, src_onnx[0], tgt_onnx[0])
        torch_pairs = top_k(src, tgt, src_torch[0], tgt_torch[0])
        report.pairs.append(
            PairParity(
                source=src_name,
                target=tgt_name,
                num_correspondences=int(torch_pairs[0].shape[0]),
                identical=all(np.array_equal(a, b) for a, b in zip(onnx_pairs, torch_pairs, strict=True)),
            )
        )
    return report
