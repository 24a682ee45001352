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
Each feature set of FEATURE_SETS is fitted and cross-validated; the one whose held-out folds flag
the fewest wrong / impossible registrations ok (then the most correct ones) is kept, unless
--features names one.
It writes {estimator: parameters} into <model stem>.confidence.json next to the model (read again
by `ugp export` when the checkpoint sits there too) and into the ONNX metadata of --model.
`--estimator ransac lgr sc2` calibrates (or evaluates) several on one encoding pass. Unless
--no-relocations, the same pass collects the re-located answers' samples
(export/calibration_samples.py) and fits (or evaluates) their model, key "relocated", on
RELOCATED_FEATURES (ugp_core.pipeline.confidence).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from export.calibration_samples import (
    Samples,
    collect,
    collect_synthetic,
    load_samples,
    save_samples,
)
from export.export_model import confidence_path
from ugp_core.config import DEFAULT_ESTIMATOR, ESTIMATORS
from ugp_core.pipeline import Registrar
from ugp_core.pipeline.confidence import (
    CORRESPONDENCE_FEATURES,
    FEATURE_NAMES,
    MIN_FACING_SHARPNESS,
    RELOCATED,
    RELOCATED_FEATURES,
    TARGET_RECALL,
    ConfidenceModel,
    choose_threshold,
    feature_columns,
    fit_logistic,
)
from ugp_core.pipeline.fallback import DEFAULT_ALTERNATIVES
from ugp_core.pipeline.model_metadata import KEY_CONFIDENCE, encode_metadata

NUM_FOLDS = 5
TARGET_REJECTION = 0.90  # share of wrong / impossible registrations that must come out not ok
FEATURE_SETS = {"correspondences": CORRESPONDENCE_FEATURES, "verified": FEATURE_NAMES}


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


def confidences_of(model: ConfidenceModel, features: np.ndarray, facing: np.ndarray) -> np.ndarray:
    """(P,) confidences of features (P, 6) with facing sharpness (P,) (NaN: not measured)."""
    return np.array(
        [
            model.confidence(f, None if np.isnan(s) else float(s))
            for f, s in zip(features, facing, strict=True)
        ]
    )


def fit(
    features: np.ndarray,
    labels: np.ndarray,
    facing: np.ndarray,
    names: tuple[str, ...],
    gate: float = MIN_FACING_SHARPNESS,
) -> ConfidenceModel:
    """The model of feature set `names` fitted on features (P, 6) in FEATURE_NAMES order and
    labels (P,) bool: the logistic weights, then the threshold for TARGET_RECALL of the correct
    samples that pass the facing-sharpness gate `gate` (facing (P,), NaN where not measured,
    passes; no provenance)."""
    intercept, weights = fit_logistic(features[:, feature_columns(names)], labels)
    ungated = ConfidenceModel(intercept, weights, 0.5, True, "", names)
    confidences = confidences_of(ungated, features, facing)
    passing = ~(facing < gate)
    if not passing[labels].any():
        raise SystemExit(f"no correct calibration registration passes the facing gate {gate}")
    threshold = choose_threshold(confidences[passing], labels[passing])
    return ConfidenceModel(intercept, weights, threshold, True, "", names, gate)


def cross_validated_ok(
    features: np.ndarray,
    labels: np.ndarray,
    facing: np.ndarray,
    names: tuple[str, ...],
    seed: int = 0,
) -> np.ndarray:
    """ok flag of every sample from a model fitted without it (NUM_FOLDS folds, stratified)."""
    rng = np.random.default_rng(seed)
    folds = np.empty(len(labels), int)
    for value in (True, False):
        members = rng.permutation(np.flatnonzero(labels == value))
        folds[members] = np.arange(len(members)) % NUM_FOLDS
    ok = np.zeros(len(labels), bool)
    for fold in range(NUM_FOLDS):
        train = folds != fold
        model = fit(features[train], labels[train], facing[train], names)
        ok[~train] = confidences_of(model, features[~train], facing[~train]) >= model.threshold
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


def _report(split: str, distances: str, samples: Samples) -> dict[str, int]:
    counts = {k: samples.kinds.count(k) for k in ("correct", "wrong", "impossible")}
    own = [k for k, h in zip(samples.kinds, samples.hypotheses, strict=True) if h == 0]
    num_overlapping = sum(k != "impossible" for k in own)
    num_alternatives = len(own) and len(samples.kinds) - len(own)
    alternatives_correct = sum(
        k == "correct" for k, h in zip(samples.kinds, samples.hypotheses, strict=True) if h
    )
    print(
        f"{split}: {num_overlapping} pairs at {distances}, "
        f"RR {100 * own.count('correct') / max(num_overlapping, 1):.1f} %; "
        f"{counts['impossible']} non-overlapping pairs; {num_alternatives} alternative "
        f"hypotheses ({alternatives_correct} correct)"
    )
    _print_feature_means(samples, counts)
    return counts


def _report_relocations(split: str, samples: Samples) -> dict[str, int]:
    counts = {k: samples.kinds.count(k) for k in ("correct", "wrong", "impossible")}
    print(
        f"{split}: {len(samples.kinds)} re-located answers: {counts['correct']} correct, "
        f"{counts['wrong']} wrong (overlapping pairs), {counts['impossible']} of "
        "non-overlapping pairs"
    )
    _print_feature_means(samples, counts)
    return counts


def _print_feature_means(samples: Samples, counts: dict[str, int]) -> None:
    features = np.array(samples.features)
    for kind in counts:
        rows = features[np.array(samples.kinds) == kind]
        if len(rows):
            means = ", ".join(
                f"{n} {v:.3f}" for n, v in zip(FEATURE_NAMES, rows.mean(axis=0), strict=True)
            )
            print(f"  {kind:<10} mean features: {means}")


def evaluate(stored: ConfidenceModel, samples: Samples, counts: dict[str, int]) -> bool:
    """Print the stored parameters' separation and ok rates; True when they pass the bar."""
    labels = samples.labels
    confidences = np.array(samples.confidences)
    print(
        f"stored parameters ({'calibrated' if stored.calibrated else 'UNCALIBRATED prior'}): "
        f"{stored.provenance}"
    )
    print(f"AUC {auc(confidences, labels):.3f}")
    shares = rates(confidences, samples.kinds, stored.threshold)
    _print_rates(f"at threshold {stored.threshold:.3f}", shares, counts)
    rejected = (
        1 - np.mean(confidences[~labels] >= stored.threshold) if (~labels).any() else float("nan")
    )
    accepted = shares.get("correct", float("nan"))
    passed = bool(accepted >= TARGET_RECALL and rejected >= TARGET_REJECTION)
    print(
        f"acceptance (>= {100 * TARGET_RECALL:.0f} % correct ok, >= "
        f"{100 * TARGET_REJECTION:.0f} % wrong/impossible not ok): correct ok "
        f"{100 * accepted:.0f} %, wrong/impossible not ok {100 * rejected:.0f} % -> "
        f"{'PASS' if passed else 'FAIL'}"
    )
    return passed


def _cross_validated_rates(
    samples: Samples, counts: dict[str, int], names: tuple[str, ...]
) -> dict[str, float]:
    cv_ok = cross_validated_ok(
        np.array(samples.features), samples.labels, np.array(samples.facing), names
    )
    kinds_array = np.array(samples.kinds)
    return {k: float(cv_ok[kinds_array == k].mean()) for k in counts if counts[k]}


def _choose_feature_set(samples: Samples, counts: dict[str, int]) -> str:
    """Name of the FEATURE_SETS entry with the lowest cross-validated ok share of the wrong and
    impossible registrations (ties: the higher ok share of the correct ones, then fewer
    features); printing each set's rates."""
    scores = {}
    for name, names in FEATURE_SETS.items():
        cv = _cross_validated_rates(samples, counts, names)
        _print_rates(f"{NUM_FOLDS}-fold cross-validated, {name} features", cv, counts)
        negatives = ("wrong", "impossible")
        false_ok = sum(cv.get(k, 0.0) * counts[k] for k in negatives) / max(
            sum(counts[k] for k in negatives), 1
        )
        scores[name] = (false_ok, -cv.get("correct", 0.0), len(names))
    return min(scores, key=lambda name: scores[name])


def calibrate(
    samples: Samples, counts: dict[str, int], source: str, feature_set: str | None = None
) -> ConfidenceModel:
    """Fit the confidence model on the samples, printing in-sample and cross-validated rates;
    source names the calibration data in the provenance; feature_set: a FEATURE_SETS key (None:
    chosen by cross-validation when both classes have NUM_FOLDS samples, else all features;
    RELOCATED: the re-located answers' RELOCATED_FEATURES)."""
    labels = samples.labels
    if not (0 < labels.sum() < len(labels)):
        raise SystemExit("calibration needs both correct and wrong/impossible registrations")
    can_cross_validate = min(labels.sum(), (~labels).sum()) >= NUM_FOLDS
    if feature_set is None:
        feature_set = _choose_feature_set(samples, counts) if can_cross_validate else "verified"
    names = RELOCATED_FEATURES if feature_set == RELOCATED else FEATURE_SETS[feature_set]
    features, facing = np.array(samples.features), np.array(samples.facing)
    model = fit(features, labels, facing, names)
    confidences = confidences_of(model, features, facing)
    separation = auc(confidences, labels)
    in_sample = rates(confidences, samples.kinds, model.threshold)
    refused = float(np.mean(facing[labels] < MIN_FACING_SHARPNESS))
    gate_text = (
        f"facing-sharpness gate {MIN_FACING_SHARPNESS:g} "
        f"(refuses {100 * refused:.1f} % of the correct)"
    )
    _print_rates(
        f"fit ({feature_set} features, {gate_text}): AUC {separation:.3f}, "
        f"threshold {model.threshold:.3f}, in-sample",
        in_sample,
        counts,
    )
    print(
        "weights: "
        + ", ".join(f"{n} {w:+.3f}" for n, w in zip(names, model.weights, strict=True))
        + f", intercept {model.intercept:+.3f}"
    )
    provenance = (
        f"export/calibrate_confidence.py on {source}: "
        f"{counts['correct']} correct, {counts['wrong']} wrong, "
        f"{counts['impossible']} non-overlapping; {feature_set} features, {gate_text}; "
        f"AUC {separation:.3f}; "
        f"in-sample ok rates {json.dumps({k: round(v, 3) for k, v in in_sample.items()})}"
    )
    return dataclasses.replace(model, provenance=provenance)


def _register_samples(
    registrar: Registrar, args: argparse.Namespace, estimators: tuple[str, ...], synthetic: bool
) -> dict[str, Samples]:
    # Fitting adds the chain's alternative hypotheses as further samples; evaluating scores the
    # stored parameters on the estimators' own answers. Both collect re-location samples.
    alternatives = 0 if args.evaluate else DEFAULT_ALTERNATIVES
    relocations = not args.no_relocations
    if synthetic:
        return collect_synthetic(
            registrar,
            args.split,
            args.num_pairs,
            args.num_negative,
            estimators,
            alternatives,
            relocations,
        )
    return collect(
        registrar,
        Path(args.data),
        args.split,
        args.distance,
        args.num_pairs,
        args.num_negative,
        estimators,
        alternatives,
        relocations,
    )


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
    parser.add_argument(
        "--estimator",
        nargs="+",
        choices=ESTIMATORS,
        default=[DEFAULT_ESTIMATOR],
        help="estimators to calibrate or evaluate, on the same encodings (default ransac)",
    )
    parser.add_argument("--threads", type=int, default=None, help="onnxruntime threads")
    parser.add_argument(
        "--evaluate", action="store_true", help="only evaluate the model's stored parameters"
    )
    parser.add_argument(
        "--features",
        choices=sorted(FEATURE_SETS),
        default=None,
        help="feature set to fit (default: the one that cross-validates best; "
        f"{', '.join(f'{k} = {list(v)}' for k, v in FEATURE_SETS.items())})",
    )
    parser.add_argument(
        "--save-samples", type=Path, help="also write the registered samples to this .npz"
    )
    parser.add_argument(
        "--load-samples",
        type=Path,
        help="fit on the samples of an earlier --save-samples (same model) instead of registering",
    )
    parser.add_argument(
        "--no-relocations",
        action="store_true",
        help="skip the re-located answers' samples and model (ugp_core.pipeline.confidence)",
    )
    parser.add_argument(
        "--no-write-model",
        action="store_true",
        help="write only the JSON, leave the ONNX file as is",
    )
    args = parser.parse_args(argv)

    model_path = Path(args.model)
    estimators = tuple(dict.fromkeys(args.estimator))
    synthetic = args.data == "synthetic"
    registrar = Registrar(model_path, num_threads=args.threads)
    if args.load_samples:
        by_estimator = load_samples(args.load_samples, estimators)
    else:
        by_estimator = _register_samples(registrar, args, estimators, synthetic)
    if args.save_samples:
        save_samples(args.save_samples, by_estimator)
    distances = "5-40 m, every sensor" if synthetic else f"{args.distance:g} m"
    source = f"{Path(args.data).name}/{args.split} ({distances} pairs)"
    passed = True
    for estimator, samples in by_estimator.items():
        print(f"\n== {estimator} ==")
        relocated = estimator == RELOCATED
        counts = (
            _report_relocations(args.split, samples)
            if relocated
            else _report(args.split, distances, samples)
        )
        if relocated and not (0 < samples.labels.sum() < len(samples.labels)):
            print("re-located answers: need both correct and wrong ones; no model fitted")
            continue
        if args.evaluate:
            stored = (
                registrar.relocated_confidence_model()
                if relocated
                else registrar.confidence_model(estimator)
            )
            passed &= evaluate(stored, samples, counts)
            continue
        model = calibrate(samples, counts, source, RELOCATED if relocated else args.features)
        json_path = write_parameters(model_path, estimator, model, not args.no_write_model)
        written = "" if args.no_write_model else f" and the metadata of {model_path}"
        print(f"wrote {json_path}{written}")
    return 0 if passed else 1


if __name__ == "__main__":
    sys.exit(main())
