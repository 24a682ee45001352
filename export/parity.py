"""ONNX-vs-torch parity on real preprocessed clouds: the gate every export must pass.

For each cloud: max |onnx - torch| of the superpoint and of the fine features, relative to that
output's scale max |torch| (PARITY_TOLERANCE). The scale matters: features of random or trained
weights span 0.3 to 30, and float reassociation (another CPU's SIMD width and FMA, onnxruntime's
kernels for its ISA, thread counts, graph optimisation levels) moves each output by a few 1e-6 of
its scale, so an absolute bound passes on one host and fails on the next. For each
consecutive pair of clouds: the superpoint correspondences (ugp_core.matching top-k, the
model's matching config) computed from ONNX features equal those from torch features, except
that pairs scored within TIE_BAND of the k-th score may swap in or out: with a large k the tail of
the ranking holds near-equal scores, which 1e-5 feature differences legitimately reorder.
The ONNX side runs through the pipeline's own OnnxEncoder (same session options as production).
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field, replace

import numpy as np
import torch

from ugp_core.matching import superpoint_correspondences
from ugp_core.model import UGP, CloudEncoder, encoder_arrays
from ugp_core.pipeline.onnx_encoder import OnnxEncoder
from ugp_core.preprocess import CloudInputs, preprocess_cloud

# max |onnx - torch| / max |torch| allowed per output. Measured spread with the seeded random
# compact model on the parity clouds: 1.4e-6..3.1e-6 (superpoint) and 0.9e-6..2.7e-6 (fine) over
# onnxruntime graph optimisation disable/basic/extended/all x 1/2 intra-op threads x torch 1/2
# threads on one host; 4.0e-6 / 3.7e-6 on an AMD EPYC host. A 1e-2 change of one attention weight
# gives > 1e-2. The bound leaves 25x headroom over the largest reassociation seen.
PARITY_TOLERANCE = 1e-4
TIE_BAND = (
    1e-3  # relative: a swapped top-k member must score within this fraction of the k-th score
)


class ParityError(RuntimeError):
    """The exported graph does not reproduce the torch model."""


@dataclass(frozen=True)
class CloudParity:
    name: str
    num_points: list[int]  # per pyramid stage
    superpoint_max_abs: float
    fine_max_abs: float
    superpoint_scale: float  # max |torch superpoint feature|
    fine_scale: float  # max |torch fine feature|

    @property
    def max_relative(self) -> float:
        """The larger of the two outputs' max |onnx - torch| / max |torch|."""
        return max(
            self.superpoint_max_abs / max(self.superpoint_scale, np.finfo(np.float32).tiny),
            self.fine_max_abs / max(self.fine_scale, np.finfo(np.float32).tiny),
        )


@dataclass(frozen=True)
class PairParity:
    source: str
    target: str
    num_correspondences: int
    identical: bool  # same (src, tgt) superpoint indices in the same order
    swapped: int  # pairs selected by only one side (each a near-tie when `agree`)
    agree: bool  # identical, or every swapped pair scored within TIE_BAND of its side's k-th score


@dataclass(frozen=True)
class ParityReport:
    clouds: list[CloudParity] = field(default_factory=list)
    pairs: list[PairParity] = field(default_factory=list)
    tolerance: float = PARITY_TOLERANCE

    @property
    def max_abs(self) -> float:
        return max(max(c.superpoint_max_abs, c.fine_max_abs) for c in self.clouds)

    @property
    def max_relative(self) -> float:
        return max(c.max_relative for c in self.clouds)

    @property
    def passed(self) -> bool:
        return self.max_relative <= self.tolerance and all(p.agree for p in self.pairs)

    def to_dict(self) -> dict:
        return {
            **asdict(self),
            "max_abs": self.max_abs,
            "max_relative": self.max_relative,
            "passed": self.passed,
        }

    def summary(self) -> str:
        lines = [
            f"  {c.name}: points/stage {c.num_points}, max|d| superpoint "
            f"{c.superpoint_max_abs:.2e} (scale {c.superpoint_scale:.2e}), fine "
            f"{c.fine_max_abs:.2e} (scale {c.fine_scale:.2e}), relative {c.max_relative:.2e}"
            for c in self.clouds
        ]
        lines += [
            f"  top-{p.num_correspondences} superpoint matches {p.source}->{p.target}: "
            + (
                "identical"
                if p.identical
                else f"agree ({p.swapped} near-ties swapped or reordered)"
                if p.agree
                else "DIFFERENT"
            )
            for p in self.pairs
        ]
        return "\n".join(lines)


def _compare_selections(
    first: tuple[np.ndarray, np.ndarray, np.ndarray],
    second: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> PairParity:
    """Two top-k selections (src_idx (k,) int64, tgt_idx (k,) int64, scores (k,) float32, as
    superpoint_correspondences returns them) -> their PairParity (names left empty)."""
    identical = all(np.array_equal(a, b) for a, b in zip(first[:2], second[:2], strict=True))
    pair_sets = [set(zip(sel[0].tolist(), sel[1].tolist(), strict=True)) for sel in (first, second)]
    swapped, agree = 0, True
    for (src, tgt, scores), other in ((first, pair_sets[1]), (second, pair_sets[0])):
        only_here = np.array(
            [pair not in other for pair in zip(src.tolist(), tgt.tolist(), strict=True)], bool
        )
        swapped += int(only_here.sum())
        if only_here.any():  # scores are sorted descending: scores[-1] is this side's k-th score
            agree &= bool(np.all(scores[only_here] <= scores[-1] * (1.0 + TIE_BAND)))
    return PairParity("", "", int(first[0].shape[0]), identical, swapped, agree)


@torch.no_grad()
def _torch_features(model: UGP, inputs: CloudInputs) -> tuple[np.ndarray, np.ndarray]:
    superpoint, fine = CloudEncoder(model).eval()(
        *(torch.from_numpy(a) for a in encoder_arrays(inputs))
    )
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
                superpoint_scale=float(np.abs(torch_features[0]).max()),
                fine_scale=float(np.abs(torch_features[1]).max()),
            )
        )
    if len({tuple(c.num_points) for c in report.clouds}) < 2:
        raise ValueError("parity clouds must differ in size")
    matching = config.matching

    def top_k(
        src: CloudInputs, tgt: CloudInputs, src_features: np.ndarray, tgt_features: np.ndarray
    ):
        return superpoint_correspondences(
            src_features,
            tgt_features,
            matching.num_superpoint_correspondences,
            matching.dual_normalization,
            src.partition.node_masks,
            tgt.partition.node_masks,
        )

    for (src_name, src, src_onnx, src_torch), (tgt_name, tgt, tgt_onnx, tgt_torch) in zip(
        results, results[1:], strict=False
    ):
        onnx_pairs = top_k(src, tgt, src_onnx[0], tgt_onnx[0])
        torch_pairs = top_k(src, tgt, src_torch[0], tgt_torch[0])
        report.pairs.append(
            replace(_compare_selections(torch_pairs, onnx_pairs), source=src_name, target=tgt_name)
        )
    return report
