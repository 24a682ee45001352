"""Calibration samples: registrations of simulated pairs, labelled correct, wrong or impossible.

One pass over the pairs serves every estimator asked for: each scan is simulated (or read) and
encoded once, and every estimator matches the same encodings, so calibrating three estimators
costs one encoding pass instead of three.

Each overlapping pair gives, besides the estimator's answer, the fallback chain's alternative
hypotheses (RANSAC on the correspondences outside the earlier answers' inliers), labelled by their
own errors. They are the plausible wrong answers a confidence must refuse: alignments that a
share of the network's correspondences support, such as a road matched onto itself. The
simulated answers themselves are rarely wrong (about 1 in 10), far too few to fit on alone.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ugp_core.data import PairDataset, split_sequences
from ugp_core.data.pairs import evenly_spaced
from ugp_core.metrics import is_registered, registration_errors
from ugp_core.pipeline import Encoding, Registrar
from ugp_core.pipeline.fallback import DEFAULT_ALTERNATIVES


@dataclass
class Samples:
    features: list[np.ndarray]
    kinds: list[str]  # "correct", "wrong" (overlapping pair, failed), "impossible" (no overlap)
    confidences: list[float]
    hypotheses: list[int]  # 0: the estimator's own answer; k: the k-th alternative

    @property
    def labels(self) -> np.ndarray:
        return np.array([k == "correct" for k in self.kinds])


def _add(
    samples: Samples,
    registrar: Registrar,
    encodings: tuple[Encoding, Encoding],
    estimator: str,
    truth: np.ndarray | None,
    alternatives: int,
) -> None:
    """Register the pair of encodings with `estimator` (and, for an overlapping pair, the chain's
    first `alternatives` alternatives) and label each answer against the true transform (4, 4)
    (None: a non-overlapping pair, impossible by construction)."""
    alternatives = alternatives if truth is not None else 0
    for result, features in registrar.match_with_features(*encodings, estimator, alternatives):
        if truth is None:
            kind = "impossible"
        else:
            registered = is_registered(*registration_errors(result.transform, truth))
            kind = "correct" if registered else "wrong"
        samples.features.append(features)
        samples.kinds.append(kind)
        samples.confidences.append(result.confidence)
        samples.hypotheses.append(result.hypothesis)


def collect(
    registrar: Registrar,
    root: Path,
    split: str,
    distance: float,
    num_pairs: int,
    num_negative: int,
    estimators: tuple[str, ...],
    alternatives: int = DEFAULT_ALTERNATIVES,
) -> dict[str, Samples]:
    """Samples per estimator from a KITTI-layout root: num_pairs pairs `distance` m apart evenly
    spaced over `split` (each with `alternatives` alternative hypotheses), and num_negative pairs
    of scans from two different sequences."""
    sequences = split_sequences(root, split)
    dataset = PairDataset(sequences, distance)
    if len(dataset) == 0:
        raise SystemExit(f"{root} {split}: no pairs at {distance} m")
    if num_negative and len(sequences) < 2:
        raise SystemExit(
            f"{root} {split}: non-overlapping pairs need >= 2 sequences (different worlds)"
        )
    encodings: dict[tuple[int, int], Encoding] = {}

    def encode(s: int, frame: int) -> Encoding:
        if (s, frame) not in encodings:
            encodings[(s, frame)] = registrar.encode(sequences[s].read_scan(frame))
        return encodings[(s, frame)]

    samples = {estimator: Samples([], [], [], []) for estimator in estimators}
    jobs = [("pair", i) for i in evenly_spaced(len(dataset), num_pairs)]
    jobs += [("negative", i) for i in range(num_negative)]
    for kind, i in tqdm(jobs, desc=f"register {split} pairs", unit="pair"):
        if kind == "pair":
            s, source, target = dataset.index[i]
            pair = encode(s, source), encode(s, target)
            truth = dataset.ground_truth(i).transform
        else:  # sequence a's frame vs sequence b's frame, a != b: different worlds
            a = i % len(sequences)
            b = (a + 1 + (i // len(sequences)) % (len(sequences) - 1)) % len(sequences)
            frame_a = int(np.linspace(0, sequences[a].num_frames - 1, num_negative)[i])
            frame_b = int(np.linspace(0, sequences[b].num_frames - 1, num_negative)[-1 - i])
            pair, truth = (encode(a, frame_a), encode(b, frame_b)), None
        for estimator in estimators:
            _add(samples[estimator], registrar, pair, estimator, truth, alternatives)
    return samples


# World seeds of the synthetic calibration pairs, by split: disjoint from training (1e7 + k) and
# from the training validation set (2e7 + k).
SYNTHETIC_WORLD_SEEDS = {"val": 30_000_000, "test": 40_000_000}


def collect_synthetic(
    registrar: Registrar,
    split: str,
    num_pairs: int,
    num_negative: int,
    estimators: tuple[str, ...],
    alternatives: int = DEFAULT_ALTERNATIVES,
) -> dict[str, Samples]:
    """Samples from simulated pairs of every sensor (the training ones and the held-out hdl32) at
    5-40 m (each with `alternatives` alternative hypotheses); a negative pairs the source of pair
    k with the target of pair k + 1 (other worlds)."""
    from dataclasses import replace

    from ugp_core.data.synthetic_pairs import HELD_OUT_SENSORS, SyntheticPairConfig, SyntheticPairs

    if split not in SYNTHETIC_WORLD_SEEDS:
        raise SystemExit(
            f"synthetic calibration has splits {sorted(SYNTHETIC_WORLD_SEEDS)}, not {split!r}"
        )
    base = SyntheticPairConfig()
    config = replace(
        base, sensors=base.sensors + HELD_OUT_SENSORS, world_seed_base=SYNTHETIC_WORLD_SEEDS[split]
    )
    stream = SyntheticPairs(config)
    samples = {estimator: Samples([], [], [], []) for estimator in estimators}
    count = max(num_pairs, num_negative + 1)
    encodings = []
    for k in tqdm(range(count), desc=f"register synthetic {split} pairs", unit="pair"):
        pair = stream[k]
        source, target = registrar.encode(pair.source), registrar.encode(pair.target)
        if k <= num_negative:  # only the negatives need them again
            encodings.append((source, target))
        if k < num_pairs:
            for estimator in estimators:
                _add(
                    samples[estimator],
                    registrar,
                    (source, target),
                    estimator,
                    pair.transform,
                    alternatives,
                )
    for k in range(num_negative):
        for estimator in estimators:
            negative = (encodings[k][0], encodings[k + 1][1])
            _add(samples[estimator], registrar, negative, estimator, None, 0)
    return samples


def save_samples(path: Path, by_estimator: dict[str, Samples]) -> None:
    """Write the samples of every estimator to one .npz (refit later without registering)."""
    arrays = {}
    for estimator, samples in by_estimator.items():
        arrays[f"{estimator}.features"] = np.array(samples.features, np.float64).reshape(-1, 6)
        arrays[f"{estimator}.kinds"] = np.array(samples.kinds, dtype=str)
        arrays[f"{estimator}.confidences"] = np.array(samples.confidences, np.float64)
        arrays[f"{estimator}.hypotheses"] = np.array(samples.hypotheses, np.int64)
    np.savez(path, **arrays)


def load_samples(path: Path, estimators: tuple[str, ...]) -> dict[str, Samples]:
    """The samples save_samples wrote for `estimators`; SystemExit naming a missing one."""
    with np.load(path) as arrays:
        missing = [e for e in estimators if f"{e}.features" not in arrays]
        if missing:
            raise SystemExit(f"{path}: no samples for {missing}")
        return {
            e: Samples(
                list(arrays[f"{e}.features"]),
                [str(k) for k in arrays[f"{e}.kinds"]],
                [float(c) for c in arrays[f"{e}.confidences"]],
                [int(h) for h in arrays[f"{e}.hypotheses"]],
            )
            for e in estimators
        }
