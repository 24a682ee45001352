"""Validation during training: end-to-end torch registration of a fixed set of val pairs.

Each pair goes through `ugp_core.model.register_pair_torch_detailed` (ugp_core preprocessing ->
torch encoder -> numpy matching + LGR, the product's path) on the un-augmented pair, and is scored
with `ugp_core.metrics`: RR, RRE, RTE (registered pairs), RRE*, RTE* (all pairs), PIR (0.6 m) on
the superpoint matches, IR (1.0 m) on the point correspondences.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from tqdm import tqdm

from ugp_core.data import RegistrationPair
from ugp_core.data.pairs import evenly_spaced
from ugp_core.metrics import (
    inlier_ratio,
    patch_inlier_ratio,
    registration_errors,
    summarize_registrations,
)
from ugp_core.model import UGP, register_pair_torch_detailed
from ugp_core.preprocess import CloudInputs


class PairSubset(Sequence):
    """A fixed, evenly spaced subset of `count` pairs of a pair dataset (all pairs if fewer).

    Deterministic (no RNG) and spread over every sequence of the split, which a prefix is not.
    """

    def __init__(self, pairs: Sequence[RegistrationPair], count: int) -> None:
        self.pairs = pairs
        self.indices = np.asarray(evenly_spaced(len(pairs), int(count)), dtype=np.int64)

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, item: int) -> RegistrationPair:
        return self.pairs[int(self.indices[item])]


def _patch_points(inputs: CloudInputs, nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(P, K, 3) float32 fine points and (P, K) bool masks of the patches of `nodes` (P,) int64."""
    padded = np.concatenate([inputs.fine_points, np.zeros((1, 3), np.float32)])
    return padded[inputs.partition.knn_indices[nodes]], inputs.partition.knn_masks[nodes]


def pair_metrics(model: UGP, pair: RegistrationPair) -> dict[str, float]:
    """RRE (deg), RTE (m), PIR, IR and the correspondence count of one registered pair."""
    result = register_pair_torch_detailed(model, pair.source, pair.target)
    rre, rte = registration_errors(result.transform, pair.transform)
    src_patches = _patch_points(result.src_inputs, result.superpoint_pairs[:, 0])
    tgt_patches = _patch_points(result.tgt_inputs, result.superpoint_pairs[:, 1])
    corr = result.correspondences
    return {
        "RRE": float(rre),
        "RTE": float(rte),
        "PIR": patch_inlier_ratio(
            src_patches[0], tgt_patches[0], src_patches[1], tgt_patches[1], pair.transform
        ),
        "IR": inlier_ratio(corr.src_points, corr.tgt_points, pair.transform),
        "num_correspondences": int(len(corr.src_points)),
    }


def validate(
    model: UGP, pairs: Sequence[RegistrationPair], show_progress: bool = True
) -> dict[str, Any]:
    """Aggregate metrics over `pairs`: RR, RRE, RTE, RRE*, RTE*, num_pairs, num_registered
    (ugp_core.metrics.summarize_registrations) + mean PIR, IR, num_correspondences + seconds."""
    if len(pairs) == 0:
        raise ValueError("validation needs at least one pair")
    start = time.perf_counter()
    per_pair = [
        pair_metrics(model, pair)
        for pair in tqdm(pairs, desc="validate", leave=False, disable=not show_progress)
    ]
    summary: dict[str, Any] = summarize_registrations(
        [m["RRE"] for m in per_pair], [m["RTE"] for m in per_pair]
    )
    for name in ("PIR", "IR", "num_correspondences"):
        summary[name] = float(np.mean([m[name] for m in per_pair]))
    summary["seconds"] = time.perf_counter() - start
    return summary
