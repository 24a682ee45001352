"""The global estimators on the very same correspondences, and where consensus cannot help.

Run: .venv/bin/python -m bench.bench_estimators [--num-pairs 120] [--threads 2]

Pairs: simulated on demand for every sensor at 5-40 m (the calibration's validation stream,
ugp_core.data.synthetic_pairs, from world seeds of their own: 3e7 + OFFSET + k, so no pair is a
calibration pair). Each pair is encoded and matched once (ugp_core.pipeline.coarse_to_fine);
RANSAC, LGR and SC2 then estimate from its correspondences, with no refinement, and each answer
is scored against the truth (RRE < 5 deg and RTE < 2 m). Per distance bin: RR of each estimator
and the median estimate time. For every pair an estimator gets wrong, the true transform's
inlier count (correspondences within the acceptance radius) is compared with the answer's: when
the truth has fewer, no estimator that maximises consensus can choose it, and only better
correspondences help.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from tqdm import tqdm

from export.calibration_samples import synthetic_stream
from ugp_core.estimators import ESTIMATORS
from ugp_core.metrics import is_registered, registration_errors
from ugp_core.pipeline import Registrar
from ugp_core.pipeline.coarse_to_fine import estimate_transform, inlier_mask, match_encodings

OFFSET = 777  # world seeds past the calibration's pairs
BINS = ((5.0, 15.0), (15.0, 25.0), (25.0, 35.0), (35.0, 40.5))  # m


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--num-pairs", type=int, default=120)
    parser.add_argument("--threads", type=int, default=2, help="onnxruntime intra-op threads")
    args = parser.parse_args(argv)

    registrar = Registrar(num_threads=args.threads)
    matching = registrar.config.matching
    stream = synthetic_stream("val", OFFSET)
    rows: dict[str, list[tuple[float, bool]]] = {e: [] for e in ESTIMATORS}
    times: dict[str, list[float]] = {e: [] for e in ESTIMATORS}
    beyond_consensus = {e: 0 for e in ESTIMATORS}
    for k in tqdm(range(args.num_pairs), desc="pairs", unit="pair"):
        pair = stream[k]
        source, target = registrar.encode(pair.source), registrar.encode(pair.target)
        matches = match_encodings(source, target, matching, registrar.dustbin_score)
        correspondences = matches.correspondences
        truth = np.asarray(pair.transform, np.float64)
        distance = float(np.linalg.norm(truth[:3, 3]))
        truth_inliers = int(inlier_mask(correspondences, truth, matching.acceptance_radius).sum())
        for estimator in ESTIMATORS:
            start = time.perf_counter()
            transform, inliers = estimate_transform(correspondences, estimator, matching)
            times[estimator].append(time.perf_counter() - start)
            right = bool(is_registered(*registration_errors(transform, truth)))
            rows[estimator].append((distance, right))
            beyond_consensus[estimator] += not right and truth_inliers < inliers
    header = " | ".join(f"RR {lo:g}-{min(hi, 40):g} m" for lo, hi in BINS)
    print(f"| estimator | {header} | RR all | median estimate | wrong, truth has fewer inliers |")
    print("| --- " * (len(BINS) + 4) + "|")
    for estimator, results in rows.items():
        cells = []
        for lo, hi in BINS:
            inside = [right for distance, right in results if lo <= distance < hi]
            cells.append(f"{sum(inside)} / {len(inside)}")
        wrong = sum(not right for _, right in results)
        print(
            f"| {estimator} | {' | '.join(cells)} | "
            f"{100 * np.mean([right for _, right in results]):.1f} % | "
            f"{1000 * statistics.median(times[estimator]):.0f} ms | "
            f"{beyond_consensus[estimator]} of {wrong} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
