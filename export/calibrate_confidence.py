r"""Calibrate (or evaluate) Registration.confidence / ok of an exported model on simulated data.

Fit (default) on the validation split:
    .venv/bin/python -m export.calibrate_confidence --model ugp_core/assets/ugp_compact.onnx \
        --data data/sim/hdl64
Evaluate the stored parameters on the test split (the release bar: >= 95 % of the correct
registrations ok, >= 90 % of the wrong or impossible ones not ok, on 50 pairs + 20 non-overlapping):
    .venv/bin/python -m export.calibrate_confidence --model ugp_core/assets/ugp_compact.onnx \
        --split test --evaluate

Fit on the product's mix instead (every training sensor and hdl32, 5-40 m, simulated on demand
in worlds of their own; --split test draws other worlds):
    .venv/bin/python -m export.calibrate_confidence --model ugp_core/assets/ugp_compact.onnx \
        --data synthetic

Pairs: --num-pairs registration pairs at --distance m (GeoTransformer protocol, evenly spaced over
the split), labelled correct when RRE < 5 deg and RTE < 2 m; plus --num-negative non-overlapping
pairs (scans of two different sequences = different simulated worlds), impossible by construction.
Fitting uses ugp_core.pipeline.confidence (logistic model + threshold for 95 % recall of the
correct ones) and reports the separation on the calibration pairs and by 5-fold cross-validation.
It writes {estimator: parameters} into <model stem>.confidence.json next to the model (read again
by `ugp export` when the checkpoint sits there too) and into the ONNX metadata of --model.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from export.export_model import confidence_path
from ugp_core.config import DEFAULT_ESTIMATOR, ESTIMATORS
from ugp_core.data import PairDataset, split_sequences
from ugp_core.data.pairs import evenly_spaced
from ugp_core.metrics import is_registered, registration_errors
from ugp_core.pipeline import Registrar
from ugp_core.pipeline.confidence import (
    FEATURE_NAMES,
    TARGET_RECALL,
    ConfidenceModel,
    choose_threshold,
    fit_logistic,
)
from ugp_core.pipeline.model_metadata import KEY_CONFIDENCE, encode_metadata

NUM_FOLDS = 5
TARGET_REJECTION = 0.90  # share of wrong / impossible registrations that must come out not ok


@dataclass
class Samples:
    features: list[np.ndarray]
    kinds: list[str]  # "correct", "wrong" (overlapping pair, failed), "impossible" (no overlap)
    confidences: list[float]

    @property
    def labels(self) -> np.ndarray:
        return np.array([k == "correct" for k in self.kinds])


def collect(
    registrar: Registrar,
    root: Path,
    split: str,
    distance: float,
    num_pairs: int,
    num_negative: int,
    estimator: str,
) -> Samples:
    sequences = split_sequences(root, split)
    dataset = PairDataset(sequences, distance)
    if len(dataset) == 0:
        raise SystemExit(f"{root} {split}: no pairs at {distance} m")
    if num_negative and len(sequences) < 2:
        raise SystemExit(
            f"{root} {split}: non-overlapping pairs need >= 2 sequences (different worlds)"
        )
    encodings: dict[tuple[int, int], object] = {}

    def encode(s: int, frame: int):
        if (s, frame) not in encodings:
            encodings[(s, frame)] = registrar.encode(sequences[s].read_scan(frame))
        return encodings[(s, frame)]

    samples = Samples([], [], [])
    jobs = [("pair", i) for i in evenly_spaced(len(dataset), num_pairs)]
    jobs += [("negative", i) for i in range(num_negative)]
    for kind, i in tqdm(jobs, desc=f"register {split} pairs ({estimator})", unit="pair"):
        if kind == "pair":
            s, source, target = dataset.index[i]
            result, features = registrar.match_with_features(
                encode(s, source), encode(s, target), estimator
            )
            rre, rte = registration_errors(result.transform, dataset.ground_truth(i).transform)
            label = "correct" if is_registered(rre, rte) else "wrong"
        else:  # sequence a's frame vs sequence b's frame, a != b: different worlds
            a = i % len(sequences)
            b = (a + 1 + (i // len(sequences)) % (len(sequences) - 1)) % len(sequences)
            frame_a = int(np.linspace(0, sequences[a].num_frames - 1, num_negative)[i])
            frame_b = int(np.linspace(0, sequences[b].num_frames - 1, num_negative)[-1 - i])
            result, features = registrar.match_with_features(
                encode(a, frame_a), encode(b, frame_b), estimator
            )
            label = "impossible"
        samples.features.append(features)
        samples.kinds.append(label)
        samples.confidences.append(result.confidence)
    return samples


# World seeds of the synthetic calibration pairs, by split: disjoint from training (1e7 + k) and
# from the training validation set (2e7 + k).
SYNTHETIC_WORLD_SEEDS = {"val": 30_000_000, "test": 40_000_000}


def collect_synthetic(
    registrar: Registrar, split: str, num_pairs: int, num_negative: int, estimator: str
) -> Samples:
    """Samples from simulated pairs of every sensor (the training ones and the held-out hdl32) at
    5-40 m; a negative pairs the source of pair k with the target of pair k + 1 (other worlds)."""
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
    samples = Samples([], [], [])
    count = max(num_pairs, num_negative + 1)
    encodings = []
    for k in tqdm(
        range(count), desc=f"register synthetic {split} pairs ({estimator})", unit="pair"
    ):
        pair = stream[k]
        source, target = registrar.encode(pair.source), registrar.encode(pair.target)
        if k <= num_negative:  # only the negatives need them again
            encodings.append((source, target))
        if k < num_pairs:
            result, features = registrar.match_with_features(source, target, estimator)
            rre, rte = registration_errors(result.transform, pair.transform)
            samples.features.append(features)
            samples.kinds.append("correct" if is_registered(rre, rte) else "wrong")
            samples.confidences.append(result.confidence)
    for k in range(num_negative):
        result, features = registrar.match_with_features(
            encodings[k][0], encodings[k + 1][1], estimator
        )
        samples.features.append(features)
        samples.kinds.append("impossible")
        samples.confidences.append(result.confidence)
    return samples


def auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Probability that a correct registration scores above a wrong one (ties count half)."""
    positive, negative = scores[labels], scores[~labels]
    if not (len(positive) and len(negative)):
        return float("nan")
    greater = (positive[:, None] > negative[None, :]).mean()
    ties = (positive[:, None] == negative[None, :]).mean()
    return float(greater + 0.5 * ties)


def rates(confidences: np.ndarray, kinds: list[str], threshold: float) -> dict[str, float]:
    """Share of each kind that comes out ok (ok = confidence >= threshold)."""
    kinds_array = np.array(kinds)
    return {
        k: float(np.mean(confidences[kinds_array == k] >= threshold))
        for k in ("correct", "wrong", "impossible")
        if np.any(kinds_array == k)
    }


def fit(features: np.ndarray, labels: np.ndarray) -> tuple[float, tuple[float, ...], float]:
    intercept, weights = fit_logistic(features, labels)
    logits = intercept + features @ np.array(weights)
    confidences = 0.5 * (1.0 + np.tanh(0.5 * logits))
    return intercept, weights, choose_threshold(confidences, labels)


def cross_validated_ok(features: np.ndarray, labels: np.ndarray, seed: int = 0) -> np.ndarray:
    """ok flag of every sample from a model fitted without it (NUM_FOLDS folds, stratified)."""
    rng = np.random.default_rng(seed)
    folds = np.empty(len(labels), int)
    for value in (True, False):
        members = rng.permutation(np.flatnonzero(labels == value))
        folds[members] = np.arange(len(members)) % NUM_FOLDS
    ok = np.zeros(len(labels), bool)
    for fold in range(NUM_FOLDS):
        train = folds != fold
        intercept, weights, threshold = fit(features[train], labels[train])
        logits = intercept + features[~train] @ np.array(weights)
        ok[~train] = 0.5 * (1.0 + np.tanh(0.5 * logits)) >= threshold
    return ok


def _print_rates(title: str, shares: dict[str, float], counts: dict[str, int]) -> None:
    parts = [f"{k} ok {100 * v:.0f} % of {counts[k]}" for k, v in shares.items()]
    print(f"{title}: " + ", ".join(parts))


def write_parameters(
    model_path: Path, estimator: str, model: ConfidenceModel, write_model: bool
) -> Path:
    json_path = confidence_path(model_path)
    stored = json.loads(json_path.read_text()) if json_path.exists() else {}
    stored[estimator] = model.to_dict()
    json_path.write_text(json.dumps(stored, indent=2) + "\n")
    if write_model:
        import onnx

        proto = onnx.load(str(model_path))
        props = {p.key: p.value for p in proto.metadata_props}
        current = json.loads(props.get(KEY_CONFIDENCE, "{}"))
        current[estimator] = model.to_dict()
        props.update(encode_metadata({KEY_CONFIDENCE: current}))
        del proto.metadata_props[:]
        for key, value in sorted(props.items()):
            entry = proto.metadata_props.add()
            entry.key, entry.value = key, value
        onnx.save(proto, str(model_path))
    return json_path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Calibrate or evaluate the confidence / ok flag of a model."
    )
    parser.add_argument("--model", required=True, help="exported ONNX model")
    parser.add_argument(
        "--data",
        default="data/sim/hdl64",
        help="KITTI-layout root with splits.json, or 'synthetic' (every sensor, 5-40 m)",
    )
    parser.add_argument(
        "--split", default="val", help="split to use (default val; test with --evaluate)"
    )
    parser.add_argument(
        "--distance", type=float, default=10.0, help="pair distance in m (default 10)"
    )
    parser.add_argument("--num-pairs", type=int, default=50)
    parser.add_argument(
        "--num-negative", type=int, default=20, help="non-overlapping pairs (default 20)"
    )
    parser.add_argument("--estimator", choices=ESTIMATORS, default=DEFAULT_ESTIMATOR)
    parser.add_argument("--threads", type=int, default=None, help="onnxruntime threads")
    parser.add_argument(
        "--evaluate", action="store_true", help="only evaluate the model's stored parameters"
    )
    parser.add_argument(
        "--no-write-model",
        action="store_true",
        help="write only the JSON, leave the ONNX file as is",
    )
    args = parser.parse_args(argv)

    model_path = Path(args.model)
    registrar = Registrar(model_path, num_threads=args.threads)
    synthetic = args.data == "synthetic"
    if synthetic:
        samples = collect_synthetic(
            registrar, args.split, args.num_pairs, args.num_negative, args.estimator
        )
    else:
        samples = collect(
            registrar,
            Path(args.data),
            args.split,
            args.distance,
            args.num_pairs,
            args.num_negative,
            args.estimator,
        )
    distances = "5-40 m, every sensor" if synthetic else f"{args.distance:g} m"
    features, labels = np.array(samples.features), samples.labels
    counts = {k: samples.kinds.count(k) for k in ("correct", "wrong", "impossible")}
    num_overlapping = counts["correct"] + counts["wrong"]
    print(
        f"{args.split}: {num_overlapping} pairs at {distances}, "
        f"RR {100 * counts['correct'] / num_overlapping:.1f} %; "
        f"{counts['impossible']} non-overlapping pairs"
    )
    for kind in counts:
        rows = features[np.array(samples.kinds) == kind]
        if len(rows):
            means = ", ".join(
                f"{n} {v:.3f}" for n, v in zip(FEATURE_NAMES, rows.mean(axis=0), strict=True)
            )
            print(f"  {kind:<10} mean features: {means}")

    if args.evaluate:
        stored = registrar.confidence_model(args.estimator)
        confidences = np.array(samples.confidences)
        print(
            f"stored parameters ({'calibrated' if stored.calibrated else 'UNCALIBRATED prior'}): "
            f"{stored.provenance}"
        )
        print(f"AUC {auc(confidences, labels):.3f}")
        shares = rates(confidences, samples.kinds, stored.threshold)
        _print_rates(f"at threshold {stored.threshold:.3f}", shares, counts)
        rejected = (
            1 - np.mean(confidences[~labels] >= stored.threshold)
            if (~labels).any()
            else float("nan")
        )
        accepted = shares.get("correct", float("nan"))
        passed = accepted >= TARGET_RECALL and rejected >= TARGET_REJECTION
        print(
            f"acceptance (>= {100 * TARGET_RECALL:.0f} % correct ok, >= "
            f"{100 * TARGET_REJECTION:.0f} % wrong/impossible not ok): correct ok "
            f"{100 * accepted:.0f} %, wrong/impossible not ok {100 * rejected:.0f} % -> "
            f"{'PASS' if passed else 'FAIL'}"
        )
        return 0 if passed else 1

    if not (0 < labels.sum() < len(labels)):
        raise SystemExit("calibration needs both correct and wrong/impossible registrations")
    intercept, weights, threshold = fit(features, labels)
    model = ConfidenceModel(intercept, weights, threshold, calibrated=True, provenance="")
    confidences = np.array([model.confidence(f) for f in features])
    separation = auc(confidences, labels)
    in_sample = rates(confidences, samples.kinds, threshold)
    cv_ok = (
        cross_validated_ok(features, labels)
        if min(labels.sum(), (~labels).sum()) >= NUM_FOLDS
        else None
    )
    _print_rates(
        f"fit: AUC {separation:.3f}, threshold {threshold:.3f}, in-sample", in_sample, counts
    )
    if cv_ok is not None:
        kinds = np.array(samples.kinds)
        cv = {k: float(cv_ok[kinds == k].mean()) for k in counts if counts[k]}
        _print_rates(f"{NUM_FOLDS}-fold cross-validated", cv, counts)
    provenance = (
        f"export/calibrate_confidence.py on {Path(args.data).name}/{args.split}: "
        f"{counts['correct']} correct, {counts['wrong']} wrong ({distances} pairs), "
        f"{counts['impossible']} non-overlapping; AUC {separation:.3f}; in-sample ok rates "
        f"{json.dumps({k: round(v, 3) for k, v in in_sample.items()})}"
    )
    model = ConfidenceModel(intercept, weights, threshold, calibrated=True, provenance=provenance)
    json_path = write_parameters(model_path, args.estimator, model, not args.no_write_model)
    print(
        f"wrote {json_path}" + ("" if args.no_write_model else f" and the metadata of {model_path}")
    )
    print(
        "weights: "
        + ", ".join(f"{n} {w:+.3f}" for n, w in zip(FEATURE_NAMES, weights, strict=True))
        + f", intercept {intercept:+.3f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
