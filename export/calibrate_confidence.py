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
Fitting (export/confidence_fit.py) uses ugp_core.pipeline.confidence (logistic model + threshold
for 95 % recall of the correct ones) and reports the separation on the calibration pairs and by
5-fold cross-validation.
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
from export.confidence_fit import FEATURE_SETS, auc, calibrate, print_rates, rates
from export.export_model import confidence_path
from ugp_core.config import DEFAULT_ESTIMATOR, ESTIMATORS
from ugp_core.pipeline import Registrar
from ugp_core.pipeline.confidence import (
    FEATURE_NAMES,
    RELOCATED,
    TARGET_RECALL,
    ConfidenceModel,
)
from ugp_core.pipeline.fallback import DEFAULT_ALTERNATIVES
from ugp_core.pipeline.model_metadata import KEY_CONFIDENCE, encode_metadata

TARGET_REJECTION = 0.90  # share of wrong / impossible registrations that must come out not ok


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


def _report(pairs: str, samples: Samples) -> dict[str, int]:
    """Print what the samples hold (`pairs`: where their pairs come from) and return the count
    of each kind."""
    counts = {k: samples.kinds.count(k) for k in ("correct", "wrong", "impossible")}
    own = [k for k, h in zip(samples.kinds, samples.hypotheses, strict=True) if h == 0]
    num_overlapping = sum(k != "impossible" for k in own)
    num_alternatives = len(own) and len(samples.kinds) - len(own)
    alternatives_correct = sum(
        k == "correct" for k, h in zip(samples.kinds, samples.hypotheses, strict=True) if h
    )
    print(
        f"{pairs}: {num_overlapping} pairs, "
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
    print_rates(f"at threshold {stored.threshold:.3f}", shares, counts)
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
        by_estimator, source = load_samples(args.load_samples, estimators)
    else:
        distances = "5-40 m, every sensor" if synthetic else f"{args.distance:g} m"
        source = f"{Path(args.data).name}/{args.split} ({distances} pairs)"
        by_estimator = _register_samples(registrar, args, estimators, synthetic)
    if args.save_samples:
        save_samples(args.save_samples, by_estimator, source)
    passed = True
    for estimator, samples in by_estimator.items():
        print(f"\n== {estimator} ==")
        relocated = estimator == RELOCATED
        counts = _report_relocations(args.split, samples) if relocated else _report(source, samples)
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
