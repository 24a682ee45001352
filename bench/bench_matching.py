"""Speed of the numpy matching/estimation core (target: LGR <= 30 ms median).

Run: .venv/bin/python -m bench.bench_matching [--runs 20]

Workloads (synthetic, seeded):
- LGR: 5000 correspondences in 256 patches, 70 % outliers (correct patches: local inliers with
  1.5 cm noise and local mismatches; wrong patches: targets random in the scene).
- Sinkhorn: scores (256, 64, 64) -> log plan (256, 65, 65), 100 iterations, ~10 % padding.
- RANSAC: the LGR correspondences (70 % outliers), and 3000 clustered ones at 90 % outliers.
Prints the median and 90th percentile wall time per call, and the median CPU time, in ms.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from ugp_core.matching import (
    Correspondences,
    local_to_global_registration,
    log_optimal_transport,
    ransac_registration,
)

SCENE_LOW = np.array([-50.0, -50.0, -2.0])
SCENE_HIGH = np.array([50.0, 50.0, 8.0])
PATCH_RADIUS = 3.0
NOISE = 0.015


def _transform(rng: np.random.Generator) -> np.ndarray:
    transform = np.eye(4)
    angles = [rng.uniform(-180.0, 180.0), *rng.uniform(-5.0, 5.0, 2)]
    transform[:3, :3] = Rotation.from_euler("zyx", angles, degrees=True).as_matrix()
    transform[:3, 3] = rng.uniform(-30.0, 30.0, 3)
    return transform


def _apply(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ transform[:3, :3].T + transform[:3, 3]


def patch_correspondences(
    rng: np.random.Generator,
    transform: np.ndarray,
    num_corr: int,
    num_patches: int,
    outlier_ratio: float,
) -> Correspondences:
    sizes = rng.multinomial(num_corr, np.full(num_patches, 1.0 / num_patches))
    budget = round((1.0 - outlier_ratio) * num_corr)
    src_parts, tgt_parts = [], []
    for size in sizes:
        center = rng.uniform(SCENE_LOW, SCENE_HIGH)
        src = center + rng.uniform(-PATCH_RADIUS, PATCH_RADIUS, (size, 3))
        inliers = min(budget, int(round(size * rng.uniform(0.7, 1.0))))
        budget -= inliers
        if inliers:
            wrong = center + rng.uniform(-PATCH_RADIUS, PATCH_RADIUS, (size, 3))
            tgt = _apply(transform, np.concatenate([src[:inliers], wrong[inliers:]]))
            tgt[:inliers] += rng.normal(scale=NOISE, size=(inliers, 3))
        else:
            tgt = _apply(transform, rng.uniform(SCENE_LOW, SCENE_HIGH, (size, 3)))
        src_parts.append(src)
        tgt_parts.append(tgt)
    return Correspondences(
        np.concatenate(src_parts).astype(np.float32),
        np.concatenate(tgt_parts).astype(np.float32),
        rng.uniform(0.05, 1.0, num_corr).astype(np.float32),
        np.repeat(np.arange(num_patches), sizes).astype(np.int64),
    )


def clustered_correspondences(
    rng: np.random.Generator, transform: np.ndarray, num_corr: int, outlier_ratio: float
) -> tuple[np.ndarray, np.ndarray]:
    num_inliers = round((1.0 - outlier_ratio) * num_corr)
    centers = rng.uniform(SCENE_LOW, SCENE_HIGH, (10, 3))
    src_in = centers[rng.integers(0, 10, num_inliers)]
    src_in = src_in + rng.uniform(-PATCH_RADIUS, PATCH_RADIUS, (num_inliers, 3))
    tgt_in = _apply(transform, src_in) + rng.normal(scale=NOISE, size=src_in.shape)
    src_out = rng.uniform(SCENE_LOW, SCENE_HIGH, (num_corr - num_inliers, 3))
    tgt_out = _apply(transform, rng.uniform(SCENE_LOW, SCENE_HIGH, src_out.shape))
    src = np.concatenate([src_in, src_out]).astype(np.float32)
    return src, np.concatenate([tgt_in, tgt_out]).astype(np.float32)


def time_ms(fn: Callable[[], object], runs: int) -> tuple[float, float, float]:
    """(median wall, p90 wall, median process CPU) in ms. CPU time is reported too because the
    2-core machine is shared: wall time there includes waiting for a core."""
    fn()  # warm-up
    wall, cpu = [], []
    for _ in range(runs):
        start_wall, start_cpu = time.perf_counter(), time.process_time()
        fn()
        wall.append((time.perf_counter() - start_wall) * 1000.0)
        cpu.append((time.process_time() - start_cpu) * 1000.0)
    return float(np.median(wall)), float(np.percentile(wall, 90)), float(np.median(cpu))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    args = parser.parse_args(argv)

    rng = np.random.default_rng(0)
    transform = _transform(rng)
    lgr_corr = patch_correspondences(
        rng, transform, num_corr=5000, num_patches=256, outlier_ratio=0.7
    )
    scores = rng.normal(size=(256, 64, 64)).astype(np.float32)
    row_masks, col_masks = rng.random((256, 64)) > 0.1, rng.random((256, 64)) > 0.1
    ransac_src, ransac_tgt = clustered_correspondences(
        rng, transform, num_corr=3000, outlier_ratio=0.9
    )

    workloads: list[tuple[str, Callable[[], object]]] = [
        (
            "LGR 5000 corr / 256 patches (70% outliers)",
            lambda: local_to_global_registration(lgr_corr),
        ),
        (
            "Sinkhorn 256 x 65 x 65, 100 it",
            lambda: log_optimal_transport(scores, 1.0, 100, row_masks, col_masks),
        ),
        (
            "RANSAC 5000 corr (70% outliers)",
            lambda: ransac_registration(lgr_corr.src_points, lgr_corr.tgt_points),
        ),
        ("RANSAC 3000 corr (90% outliers)", lambda: ransac_registration(ransac_src, ransac_tgt)),
    ]
    threads = os.environ.get("OPENBLAS_NUM_THREADS", "default")
    print(
        f"numpy {np.__version__}, {os.cpu_count()} CPUs, OPENBLAS_NUM_THREADS={threads}, "
        f"{args.runs} runs"
    )
    for name, fn in workloads:
        median, p90, cpu = time_ms(fn, args.runs)
        print(f"{name:46s} median {median:7.2f} ms  p90 {p90:7.2f} ms  (CPU median {cpu:7.2f} ms)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
