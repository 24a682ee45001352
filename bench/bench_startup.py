"""What one registration from the shell costs, whole process, against a 3-line KISS-Matcher script.

Run: .venv/bin/python -m bench.bench_startup [--repeats 5] [--source A.bin --target B.bin]
     [--baseline CHECKOUT]

Each repeat runs, one after the other in this order, three fresh processes:
  1. `python -m ugp_core.cli --help`
  2. `python -m ugp_core.cli register A B --json` (the bundled model, default settings)
  3. KISS_SCRIPT on the same pair: read both KITTI .bin files with numpy and call
     `kiss_matcher.KISSMatcher(KISSMatcherConfig(0.3)).estimate(src, tgt)`, as bench/peers.py does
     (kiss_matcher comes from the `bench` extra)
and takes for each its wall time, CPU time (user + sys) and peak RSS from os.wait4 (that child's
own rusage; Linux counts the image a child was started from, so no figure is below this
benchmark's own ~30 MB). With --baseline (another checkout, e.g. `git worktree add --detach
../base main`), each repeat also runs that checkout's `ugp --help` and `ugp register` (its
directory first on sys.path) right after ours, for a before/after in the same run.

It prints the medians, the median of the per-repeat ratios register / KISS (run in the same
repeat, so a change of machine load hits both alike), ugp's start-up and teardown (wall minus
the registration's own timings_ms.total) and the issue-17 targets. Pair: the bundled sample pair
(ugp_core/assets/sample, two simulated OS1-64 scans 10 m apart) unless --source/--target name
other KITTI .bin files. The load average is printed before and after: on a shared machine compare
ratios from one run, not absolute times across runs.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

TARGET_HELP_S = 0.25
TARGET_REGISTER_OVER_KISS = 1.5
TARGET_PEAK_RSS_MB = 600.0
UGP = [sys.executable, "-m", "ugp_core.cli"]
KISS_SCRIPT = """\
import json, sys, numpy as np, kiss_matcher as km
src, tgt = (np.ascontiguousarray(np.fromfile(p, np.float32).reshape(-1, 4)[:, :3]) for p in sys.argv[1:3])
s = km.KISSMatcher(km.KISSMatcherConfig(0.3)).estimate(src, tgt); print(json.dumps([np.asarray(s.rotation).tolist(), np.asarray(s.translation).ravel().tolist()]))
"""  # noqa: E501  (three lines, as a user would write them)


@dataclass(frozen=True)
class Run:
    wall_s: float
    cpu_s: float
    peak_rss_mb: float
    stdout: str


def run_process(argv: list[str], checkout: Path | None = None) -> Run:
    """Run argv to completion (checkout: run in that directory with it first on PYTHONPATH, so
    its ugp_core is the one imported); its wall time, CPU time and peak RSS (its own rusage)."""
    env = None
    if checkout is not None:
        env = {**os.environ, "PYTHONPATH": str(checkout)}
    start = time.perf_counter()
    with tempfile.TemporaryFile() as out:
        process = subprocess.Popen(argv, stdout=out, stderr=subprocess.PIPE, cwd=checkout, env=env)
        _, status, usage = os.wait4(process.pid, 0)
        wall = time.perf_counter() - start
        process.returncode = os.waitstatus_to_exitcode(status)
        stderr = process.stderr.read().decode() if process.stderr else ""
        if process.returncode != 0:
            raise RuntimeError(f"{argv} exited {process.returncode}: {stderr[-2000:]}")
        out.seek(0)
        stdout = out.read().decode()
    # Linux reports ru_maxrss in KiB.
    return Run(wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024.0, stdout)


def _median(runs: list[Run], field: str) -> float:
    return statistics.median(getattr(run, field) for run in runs)


def _ratios(runs: list[Run], baselines: list[Run], field: str) -> list[float]:
    """Per-repeat ratio of `field`, runs over baselines (run in the same repeat)."""
    return [getattr(a, field) / getattr(b, field) for a, b in zip(runs, baselines, strict=True)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--source", type=Path, default=None, help="KITTI .bin (default: sample)")
    parser.add_argument("--target", type=Path, default=None, help="KITTI .bin (default: sample)")
    parser.add_argument(
        "--baseline", type=Path, default=None, help="checkout to compare with (before/after)"
    )
    args = parser.parse_args(argv)
    if (args.source is None) != (args.target is None):
        parser.error("give both --source and --target, or neither")
    if args.source is None:
        from ugp_core.assets import sample_pair

        pair = sample_pair()
        args.source, args.target = pair.source, pair.target
    pair_args = [str(Path(args.source).resolve()), str(Path(args.target).resolve())]
    print(f"pair: {args.source} {args.target}; load average before: {os.getloadavg()}")
    checkouts: dict[str, Path | None] = {"": Path.cwd()}
    if args.baseline is not None:
        checkouts["baseline "] = args.baseline.resolve()
    runs: dict[str, list[Run]] = {}
    startup_s: dict[str, list[float]] = {label: [] for label in checkouts}
    with tempfile.TemporaryDirectory() as scratch:
        kiss_script = Path(scratch) / "kiss_register.py"
        kiss_script.write_text(KISS_SCRIPT)
        for _ in range(args.repeats):
            for label, checkout in checkouts.items():
                runs.setdefault(f"{label}ugp --help", []).append(
                    run_process([*UGP, "--help"], checkout)
                )
                register = run_process([*UGP, "register", *pair_args, "--json"], checkout)
                runs.setdefault(f"{label}ugp register --json", []).append(register)
                result = json.loads(register.stdout)
                if not result["ok"]:
                    raise RuntimeError(f"ugp register answered not ok: {register.stdout}")
                startup_s[label].append(register.wall_s - result["timings_ms"]["total"] / 1e3)
            runs.setdefault("KISS script", []).append(
                run_process([sys.executable, str(kiss_script), *pair_args])
            )
    print(f"load average after: {os.getloadavg()}; median of {args.repeats} repeats:")
    print(f"{'command':30s} {'wall s':>8s} {'cpu s':>8s} {'peak RSS MB':>12s}")
    for name, rows in runs.items():
        print(
            f"{name:30s} {_median(rows, 'wall_s'):8.3f} {_median(rows, 'cpu_s'):8.3f} "
            f"{_median(rows, 'peak_rss_mb'):12.0f}"
        )
    for label in checkouts:
        register_runs = runs[f"{label}ugp register --json"]
        ratios = _ratios(register_runs, runs["KISS script"], "wall_s")
        print(
            f"{label}ugp register: start-up + teardown (wall - timings_ms.total) "
            f"{statistics.median(startup_s[label]):.3f} s; / KISS: wall "
            f"{statistics.median(ratios):.2f} (per repeat {', '.join(f'{r:.2f}' for r in ratios)})"
            f", cpu {statistics.median(_ratios(register_runs, runs['KISS script'], 'cpu_s')):.2f}"
        )
    ratio = statistics.median(_ratios(runs["ugp register --json"], runs["KISS script"], "wall_s"))
    help_s = _median(runs["ugp --help"], "wall_s")
    peak_mb = max(run.peak_rss_mb for run in runs["ugp register --json"])
    checks = {
        f"ugp --help <= {TARGET_HELP_S} s": help_s <= TARGET_HELP_S,
        f"register <= {TARGET_REGISTER_OVER_KISS}x KISS (wall)": ratio <= TARGET_REGISTER_OVER_KISS,
        f"register peak RSS <= {TARGET_PEAK_RSS_MB:.0f} MB (max of repeats: {peak_mb:.0f})": (
            peak_mb <= TARGET_PEAK_RSS_MB
        ),
    }
    for check, met in checks.items():
        print(f"{'met' if met else 'NOT met'}: {check}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
