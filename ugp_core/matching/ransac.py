"""RANSAC on putative correspondences: the second estimator (LGR ablation, fallback).

Vectorised: minimal 3-point samples are drawn in batches, Kabsch-fitted as one batch and scored
as one (hypotheses x correspondences) block. Before fitting, a sample is dropped when its three
pairwise distances disagree between source and target by more than 2 * inlier_threshold: no
rigid transform can then have all three points as inliers, so the sample cannot be the all-inlier
draw the stopping rule waits for (it still counts as an iteration, keeping that rule exact).
Stopping is adaptive: after each batch the number of draws needed to see one all-inlier sample
with probability `confidence`, given the best inlier ratio so far, is recomputed.
"""

from __future__ import annotations

import math

import numpy as np

from ugp_core.matching.inliers import count_inliers
from ugp_core.matching.kabsch import refit_on_inliers, weighted_kabsch

SAMPLE_SIZE = 3


def _draw_distinct_triples(rng: np.random.Generator, num_points: int, count: int) -> np.ndarray:
    """(count, 3) int64 index triples, each with three distinct entries, uniform over triples."""
    first = rng.integers(0, num_points, count)
    second = rng.integers(0, num_points - 1, count)
    second += second >= first
    low, high = np.minimum(first, second), np.maximum(first, second)
    third = rng.integers(0, num_points - 2, count)
    third += third >= low
    third += third >= high
    return np.stack([first, second, third], axis=1)


def _rigidly_consistent(
    src: np.ndarray, tgt: np.ndarray, samples: np.ndarray, slack: float
) -> np.ndarray:
    """(S,) bool: every pairwise distance of the sample agrees between src and tgt within slack."""
    src_s, tgt_s = src[samples], tgt[samples]
    consistent = np.ones(samples.shape[0], dtype=bool)
    for a, b in ((0, 1), (1, 2), (0, 2)):
        src_d = np.linalg.norm(src_s[:, a] - src_s[:, b], axis=1)
        tgt_d = np.linalg.norm(tgt_s[:, a] - tgt_s[:, b], axis=1)
        consistent &= np.abs(src_d - tgt_d) <= slack
    return consistent


def _required_iterations(inlier_ratio: float, confidence: float) -> float:
    """Draws needed to hit one all-inlier minimal sample with probability `confidence`."""
    p_good = inlier_ratio**SAMPLE_SIZE
    if p_good >= 1.0:
        return 0.0
    if p_good <= 0.0:
        return math.inf
    return math.log(1.0 - confidence) / math.log1p(-p_good)


def ransac_registration(
    src: np.ndarray,
    tgt: np.ndarray,
    inlier_threshold: float = 0.6,
    max_iterations: int = 50_000,
    confidence: float = 0.999,
    seed: int = 0,
    *,
    batch_size: int = 1024,
    max_refits: int = 20,
) -> tuple[np.ndarray, np.ndarray]:
    """Robust rigid transform from correspondences src[i] <-> tgt[i].

    src, tgt: (C, 3) float. inlier_threshold: residual bound (m). max_iterations: cap on minimal
    samples drawn. confidence: stopping probability. seed: numpy Generator seed (deterministic).
    batch_size: samples drawn, fitted and scored together. max_refits: cap on the final
    unweighted Kabsch refits on the inliers of the current estimate, which stop as soon as the
    inlier set no longer changes.
    Returns (transform (4, 4) float64 with tgt ~= T @ src, inlier_mask (C,) bool). With fewer
    than 3 correspondences: (identity, all False).
    """
    src = np.asarray(src, dtype=np.float64)
    tgt = np.asarray(tgt, dtype=np.float64)
    num_corr = src.shape[0]
    if num_corr < SAMPLE_SIZE:
        return np.eye(4), np.zeros(num_corr, dtype=bool)

    rng = np.random.default_rng(seed)
    best_transform, best_count = np.eye(4), -1
    drawn, required = 0, float(max_iterations)
    while drawn < min(required, max_iterations):
        count = min(batch_size, max_iterations - drawn)
        samples = _draw_distinct_triples(rng, num_corr, count)
        drawn += count
        samples = samples[_rigidly_consistent(src, tgt, samples, 2.0 * inlier_threshold)]
        if samples.shape[0] == 0:
            continue
        hypotheses = weighted_kabsch(src[samples], tgt[samples])
        counts = count_inliers(hypotheses, src, tgt, inlier_threshold)
        best = int(np.argmax(counts))
        if counts[best] > best_count:
            best_transform, best_count = hypotheses[best], int(counts[best])
            required = _required_iterations(best_count / num_corr, confidence)

    return refit_on_inliers(best_transform, src, tgt, inlier_threshold, max_refits)
