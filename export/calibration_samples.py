"""Calibration samples: registrations of simulated pairs, labelled correct, wrong or impossible.

One pass over the pairs serves every estimator asked for: each scan is simulated (or read) and
encoded once, and every estimator matches the same encodings, so calibrating three estimators
costs one encoding pass instead of three.

Each overlapping pair gives, besides the estimator's answer, the fallback chain's alternative
hypotheses (RANSAC on the correspondences outside the earlier answers' inliers), labelled by their
own errors. They are the plausible wrong answers a confidence must refuse: alignments that a
share of the network's correspondences support, such as a road matched onto itself. The
simulated answers themselves are rarely wrong (about 1 in 10), far too few to fit on alone.

With `relocations`, the pass also collects the samples of the re-located model (RELOCATED of
ugp_core.pipeline.confidence): the corridor search started from the true transform shifted along
its least constrained direction by +-1 and +-0.5 pair distances (the road matched onto itself, the
real failures' shape; only starts not locked there are searched), and from the default
estimator's answer on each non-overlapping pair. Every start the search moves is a sample,
labelled by its own errors.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from tqdm import tqdm

from ugp_core.config import DEFAULT_ESTIMATOR
from ugp_core.data import PairDataset, split_sequences
from ugp_core.data.pairs import evenly_spaced
from ugp_core.metrics import is_registered, registration_errors
from ugp_core.pipeline import Encoding, Registrar, Registration
from ugp_core.pipeline.confidence import RELOCATED
from ugp_core.pipeline.fallback import DEFAULT_ALTERNATIVES
from ugp_core.pipeline.refine import verification_icp

if TYPE_CHECKING:
    from ugp_core.data.synthetic_pairs import SyntheticPairs


@dataclass
class Samples:
    features: list[np.ndarray]
    kinds: list[str]  # "correct", "wrong" (overlapping pair, failed), "impossible" (no overlap)
    confidences: list[float]
    hypotheses: list[int]  # 0: the estimator's own answer; k: the k-th alternative
    facing: list[float]  # Registration.facing_sharpness, NaN where not measured (locked overall)

    @property
    def labels(self) -> np.ndarray:
        return np.array([k == "correct" for k in self.kinds])

    def append(self, result: Registration, features: np.ndarray, kind: str) -> None:
        """One labelled answer and its (6,) confidence features."""
        self.features.append(features)
        self.kinds.append(kind)
        self.confidences.append(result.confidence)
        self.hypotheses.append(result.hypothesis)
        facing = result.facing_sharpness
        self.facing.append(float("nan") if facing is None else facing)


# Starts of the re-location samples: the truth shifted by these multiples of the pair distance.
RELOCATION_SHIFTS = (1.0, -1.0, 0.5, -0.5)
SOURCE_KEY = "source"  # of a samples file: where its pairs came from


def _label(transform: np.ndarray, truth: np.ndarray | None) -> str:
    if truth is None:
        return "impossible"
    return "correct" if is_registered(*registration_errors(transform, truth)) else "wrong"


def _add_relocations(
    samples: Samples,
    registrar: Registrar,
    encodings: tuple[Encoding, Encoding],
    truth: np.ndarray | None,
    answer: np.ndarray,
) -> None:
    """Re-location samples of one pair (see the module); answer (4, 4): the default estimator's
    transform, the start on a non-overlapping pair (truth None)."""
    if truth is None:
        starts = [np.asarray(answer, np.float64)]
    else:
        truth = np.asarray(truth, np.float64)
        matching = registrar.config.matching
        direction = verification_icp(*encodings, truth, matching).weakest_direction
        distance = float(np.linalg.norm(truth[:3, 3]))
        starts = []
        for multiple in RELOCATION_SHIFTS:
            start = truth.copy()
            start[:3, 3] += multiple * distance * direction
            starts.append(start)
    for result, features in registrar.relocations_with_features(*encodings, starts):
        samples.append(result, features, _label(result.transform, truth))


def _add(
    samples: Samples,
    registrar: Registrar,
    encodings: tuple[Encoding, Encoding],
    estimator: str,
    truth: np.ndarray | None,
    alternatives: int,
) -> np.ndarray:
    """Register the pair of encodings with `estimator` (and, for an overlapping pair, the chain's
    first `alternatives` alternatives) and label each answer against the true transform (4, 4)
    (None: a non-overlapping pair, impossible by construction). Returns the estimator's own
    transform (4, 4)."""
    alternatives = alternatives if truth is not None else 0
    candidates = registrar.match_with_features(*encodings, estimator, alternatives)
    for result, features in candidates:
        samples.append(result, features, _label(result.transform, truth))
    return candidates[0][0].transform


def _add_pair(
    samples: dict[str, Samples],
    registrar: Registrar,
    encodings: tuple[Encoding, Encoding],
    truth: np.ndarray | None,
    alternatives: int,
) -> None:
    """Every estimator's samples of one pair, and its re-location samples when `samples` has a
    RELOCATED entry (started from the default estimator's answer, or the first one asked)."""
    estimators = [e for e in samples if e != RELOCATED]
    answers = {
        e: _add(samples[e], registrar, encodings, e, truth, alternatives) for e in estimators
    }
    if RELOCATED in samples:
        answer = answers.get(DEFAULT_ESTIMATOR, answers[estimators[0]])
        _add_relocations(samples[RELOCATED], registrar, encodings, truth, answer)


def _empty_samples(estimators: tuple[str, ...], relocations: bool) -> dict[str, Samples]:
    keys = (*estimators, RELOCATED) if relocations else estimators
    return {key: Samples([], [], [], [], []) for key in keys}


def collect(
    registrar: Registrar,
    root: Path,
    split: str,
    distance: float,
    num_pairs: int,
    num_negative: int,
    estimators: tuple[str, ...],
    alternatives: int = DEFAULT_ALTERNATIVES,
    relocations: bool = False,
) -> dict[str, Samples]:
    """Samples per estimator (and RELOCATED with `relocations`) from a KITTI-layout root:
    num_pairs pairs `distance` m apart evenly spaced over `split` (each with `alternatives`
    alternative hypotheses), and num_negative pairs of scans from two different sequences."""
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

    samples = _empty_samples(estimators, relocations)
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
        _add_pair(samples, registrar, pair, truth, alternatives)
    return samples


# World seeds of the synthetic calibration pairs, by split: disjoint from training (1e7 + k) and
# from the training validation set (2e7 + k).
SYNTHETIC_WORLD_SEEDS = {"val": 30_000_000, "test": 40_000_000}


def synthetic_stream(split: str, seed_offset: int = 0) -> SyntheticPairs:
    """The calibration's simulated pairs of `split` (a SYNTHETIC_WORLD_SEEDS key): every training
    sensor and the held-out hdl32 at 5-40 m, pair k in world SYNTHETIC_WORLD_SEEDS[split] +
    seed_offset + k."""
    from ugp_core.data.synthetic_pairs import HELD_OUT_SENSORS, SyntheticPairConfig, SyntheticPairs

    base = SyntheticPairConfig()
    return SyntheticPairs(
        replace(
            base,
            sensors=base.sensors + HELD_OUT_SENSORS,
            world_seed_base=SYNTHETIC_WORLD_SEEDS[split] + seed_offset,
        )
    )


def collect_synthetic(
    registrar: Registrar,
    split: str,
    num_pairs: int,
    num_negative: int,
    estimators: tuple[str, ...],
    alternatives: int = DEFAULT_ALTERNATIVES,
    relocations: bool = False,
) -> dict[str, Samples]:
    """Samples (per estimator, and RELOCATED with `relocations`) from simulated pairs of every
    sensor (the training ones and the held-out hdl32) at 5-40 m (each with `alternatives`
    alternative hypotheses); a negative pairs the source of pair k with the target of pair k + 1
    (other worlds)."""
    if split not in SYNTHETIC_WORLD_SEEDS:
        raise SystemExit(
            f"synthetic calibration has splits {sorted(SYNTHETIC_WORLD_SEEDS)}, not {split!r}"
        )
    stream = synthetic_stream(split)
    samples = _empty_samples(estimators, relocations)
    count = max(num_pairs, num_negative + 1)
    encodings = []
    for k in tqdm(range(count), desc=f"register synthetic {split} pairs", unit="pair"):
        pair = stream[k]
        source, target = registrar.encode(pair.source), registrar.encode(pair.target)
        if k <= num_negative:  # only the negatives need them again
            encodings.append((source, target))
        if k < num_pairs:
            _add_pair(samples, registrar, (source, target), pair.transform, alternatives)
    for k in range(num_negative):
        _add_pair(samples, registrar, (encodings[k][0], encodings[k + 1][1]), None, 0)
    return samples


def save_samples(path: Path, by_estimator: dict[str, Samples], source: str) -> None:
    """Write the samples of every estimator to one .npz (refit later without registering), with
    `source`, the calibration data's description that the provenance of a refit names."""
    arrays = {SOURCE_KEY: np.array(source)}
    for estimator, samples in by_estimator.items():
        arrays[f"{estimator}.features"] = np.array(samples.features, np.float64).reshape(-1, 6)
        arrays[f"{estimator}.kinds"] = np.array(samples.kinds, dtype=str)
        arrays[f"{estimator}.confidences"] = np.array(samples.confidences, np.float64)
        arrays[f"{estimator}.hypotheses"] = np.array(samples.hypotheses, np.int64)
        arrays[f"{estimator}.facing"] = np.array(samples.facing, np.float64)
    np.savez(path, **arrays)


def load_samples(path: Path, estimators: tuple[str, ...]) -> tuple[dict[str, Samples], str]:
    """The samples save_samples wrote for `estimators` (and RELOCATED when it wrote those) and
    their source; SystemExit naming a missing estimator."""
    with np.load(path) as arrays:
        missing = [e for e in estimators if f"{e}.features" not in arrays]
        if missing:
            raise SystemExit(f"{path}: no samples for {missing}")
        if f"{estimators[0]}.facing" not in arrays or SOURCE_KEY not in arrays:
            raise SystemExit(f"{path}: written by an earlier version; collect the samples again")
        source = str(arrays[SOURCE_KEY])
        if f"{RELOCATED}.features" in arrays:
            estimators = (*estimators, RELOCATED)
        by_estimator = {
            e: Samples(
                list(arrays[f"{e}.features"]),
                [str(k) for k in arrays[f"{e}.kinds"]],
                [float(c) for c in arrays[f"{e}.confidences"]],
                [int(h) for h in arrays[f"{e}.hypotheses"]],
                [float(f) for f in arrays[f"{e}.facing"]],
            )
            for e in estimators
        }
    return by_estimator, source
