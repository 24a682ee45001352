"""Cached-encoding match (Registrar.match on two stored encodings) against a baseline checkout.

Run: .venv/bin/python -m bench.bench_match [--baseline /path/to/older/checkout] [--rounds 3]
     [--repeats 10] [--data data/sim/hdl64] [--sim-pairs 3]

Timing pair: the bench_pipeline pair (its dataset pair, else the same simulated 64-beam pair).
Answer pairs: that pair, the bundled sample pair and the first 10 m pair of the first
--sim-pairs test sequences of --data. Every cloud is encoded once, here, and handed to the
children as Encoding bytes, so both code versions match the very same encodings.
Each measurement runs in a child process with PYTHONPATH set to this checkout or to --baseline
(the same Python, the bundled model of each checkout): rounds alternate current, baseline, ...,
so the machine's drift hits both alike, and the speed-up is the median of the per-round ratios.
A child reports, median over --repeats matches, the stages of timings_ms (match, estimate,
refine) and their total for
  cold: a fresh copy of both encodings per match (nothing built for them yet: one match per pair)
  warm: the same two encodings matched again (a target matched before, as in a drive or a cache)
and the answer on every answer pair: transform, inliers and the confidence features.
The machine load average is printed: other jobs on the cores slow every figure down.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
TARGET_CACHED_MATCH_MS = 50.0
TARGET_ESTIMATE_REFINE_MS = 80.0
STAGES = ("match", "estimate", "refine")
FEATURES = ("inliers", "fitness", "translation_conditioning", "alignment_sharpness")


def _child(encodings_dir: Path, repeats: int, out: Path) -> None:
    """Runs under the PYTHONPATH of the code being measured; imports only ugp_core."""
    import time

    from ugp_core.pipeline import Encoding, Registrar

    registrar = Registrar(num_threads=1)
    names = json.loads((encodings_dir / "pairs.json").read_text())

    def load(name: str, side: str) -> Encoding:
        return Encoding.from_bytes((encodings_dir / f"{name}.{side}.npz").read_bytes())

    def timed(source: Encoding, target: Encoding) -> dict[str, float]:
        start = time.perf_counter()
        timings = dict(registrar.match(source, target).timings_ms)
        timings["total"] = 1e3 * (time.perf_counter() - start)
        return timings

    answers = {}
    for name in names:
        registration = registrar.match(load(name, "source"), load(name, "target"))
        answers[name] = {
            "transform": registration.transform.tolist(),
            **{feature: float(getattr(registration, feature)) for feature in FEATURES},
        }
    timing_pair = names[0]
    timed(load(timing_pair, "source"), load(timing_pair, "target"))  # warm-up: imports, caches
    cold = [timed(load(timing_pair, "source"), load(timing_pair, "target")) for _ in range(repeats)]
    source, target = load(timing_pair, "source"), load(timing_pair, "target")
    warm = [timed(source, target) for _ in range(repeats + 1)][1:]
    medians = {
        kind: {stage: statistics.median(r[stage] for r in runs) for stage in (*STAGES, "total")}
        for kind, runs in (("cold", cold), ("warm", warm))
    }
    out.write_text(json.dumps({"answers": answers, "medians": medians}))


def _pairs(data: Path, sim_pairs: int, scratch: Path) -> dict[str, tuple[Path, Path]]:
    from bench.bench_pipeline import PAIR_DISTANCE_M, _dataset_pair, _simulated_pair
    from ugp_core.assets import sample_pair
    from ugp_core.data import make_pair_indices, split_sequences

    pairs = {"bench": _dataset_pair(data) or _simulated_pair(scratch)}
    sample = sample_pair()
    pairs["sample"] = (sample.source, sample.target)
    if (data / "splits.json").exists() and sim_pairs > 0:
        for sequence in split_sequences(data, "test")[:sim_pairs]:
            found = make_pair_indices(sequence.lidar_poses(), PAIR_DISTANCE_M)
            if found:
                scans = sorted((sequence.directory / "velodyne").glob("*.bin"))
                i, j = found[0]
                pairs[f"{data.name}/{sequence.directory.name}"] = (scans[i], scans[j])
    return pairs


def _encode_pairs(pairs: dict[str, tuple[Path, Path]], directory: Path) -> None:
    from ugp_core.io import read_points
    from ugp_core.pipeline import Registrar

    registrar = Registrar(num_threads=2)
    for name, paths in pairs.items():
        for side, path in zip(("source", "target"), paths, strict=True):
            encoding = registrar.encode(read_points(path))
            (directory / f"{name.replace('/', '_')}.{side}.npz").write_bytes(encoding.to_bytes())
    names = [name.replace("/", "_") for name in pairs]
    (directory / "pairs.json").write_text(json.dumps(names))


def _run_child(checkout: Path, encodings: Path, repeats: int, out: Path) -> dict:
    environment = {**os.environ, "PYTHONPATH": str(checkout)}
    command = [sys.executable, str(Path(__file__).resolve()), "--child", str(encodings)]
    command += ["--repeats", str(repeats), "--out", str(out)]
    subprocess.run(command, check=True, env=environment, cwd=checkout)
    return json.loads(out.read_text())


def _rotation_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle of a's rotation relative to b's (atan2: exact near 0, where arccos is not)."""
    relative = a[:3, :3].T @ b[:3, :3]
    skew = relative - relative.T
    sine = np.linalg.norm([skew[2, 1], skew[0, 2], skew[1, 0]]) / 2.0
    return float(np.degrees(np.arctan2(sine, (np.trace(relative) - 1.0) / 2.0)))


def _print_agreement(current: dict, baseline: dict) -> None:
    print("\nanswers, current vs baseline (differences):")
    print(
        f"  {'pair':<16} {'rot deg':>8} {'trans m':>8} " + " ".join(f"{f:>12.12}" for f in FEATURES)
    )
    for name, mine in current.items():
        theirs = baseline[name]
        a, b = np.array(mine["transform"]), np.array(theirs["transform"])
        shifts = " ".join(f"{mine[f] - theirs[f]:>12.3g}" for f in FEATURES)
        translation = float(np.linalg.norm(a[:3, 3] - b[:3, 3]))
        print(f"  {name:<16} {_rotation_deg(a, b):8.2g} {translation:8.2g} {shifts}")


def _print_medians(label: str, medians: dict) -> None:
    for kind in ("cold", "warm"):
        stages = medians[kind]
        split = ", ".join(f"{stage} {stages[stage]:.1f}" for stage in STAGES)
        print(f"  {label:<8} {kind}: total {stages['total']:6.1f} ms ({split})")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", help="another checkout of the project to compare with")
    parser.add_argument("--data", default="data/sim/hdl64", help="KITTI-layout root (test split)")
    parser.add_argument("--sim-pairs", type=int, default=3, help="test sequences for answers")
    parser.add_argument("--rounds", type=int, default=3, help="alternating child runs per code")
    parser.add_argument("--repeats", type=int, default=10, help="matches per child (median)")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        _child(Path(args.child), args.repeats, Path(args.out))
        return 0

    sys.path.insert(0, str(ROOT))
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    checkouts = {"current": ROOT}
    if args.baseline:
        checkouts["baseline"] = Path(args.baseline).resolve()
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        pairs = _pairs(Path(args.data), args.sim_pairs, scratch)
        for name, (source, target) in pairs.items():
            print(f"pair {name}: {source} -> {target}")
        _encode_pairs(pairs, scratch)
        runs: dict[str, list[dict]] = {label: [] for label in checkouts}
        for round_index in range(args.rounds):
            for label, checkout in checkouts.items():
                out = scratch / f"{label}.{round_index}.json"
                runs[label].append(_run_child(checkout, scratch, args.repeats, out))

    print(f"\ncached match on the bench pair, median of {args.repeats} per round:")
    for label, results in runs.items():
        for round_index, result in enumerate(results):
            _print_medians(f"{label}[{round_index}]", result["medians"])
    current = runs["current"]
    warm_total = statistics.median(r["medians"]["warm"]["total"] for r in current)
    estimate_refine = statistics.median(
        r["medians"]["warm"]["estimate"] + r["medians"]["warm"]["refine"] for r in current
    )
    verdict = lambda value, target: "ok" if value <= target else "OVER TARGET"  # noqa: E731
    print(
        f"current, warm: match {warm_total:.1f} ms (target <= {TARGET_CACHED_MATCH_MS:.0f}: "
        f"{verdict(warm_total, TARGET_CACHED_MATCH_MS)}); estimate + refine "
        f"{estimate_refine:.1f} ms (target <= {TARGET_ESTIMATE_REFINE_MS:.0f}: "
        f"{verdict(estimate_refine, TARGET_ESTIMATE_REFINE_MS)})"
    )
    if "baseline" in runs:
        for kind in ("cold", "warm"):
            for stage in (*STAGES, "total"):
                ratios = [
                    b["medians"][kind][stage] / c["medians"][kind][stage]
                    for c, b in zip(current, runs["baseline"], strict=True)
                ]
                print(
                    f"  baseline / current, {kind} {stage}: {statistics.median(ratios):.2f}x "
                    "(median of per-round ratios)"
                )
        _print_agreement(current[0]["answers"], runs["baseline"][0]["answers"])
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
