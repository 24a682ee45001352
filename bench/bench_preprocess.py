"""Speed of the per-cloud numpy preprocessing on a 64-beam-like scan (not a test: prints medians).

Run: .venv/bin/python -m bench.bench_preprocess [--repeats 20] [--seed 0]

Times, per repeat on the same synthetic scan (ugp_core/data/analytic_scan.py, ~125k points):
build_pyramid (5 stages, default PyramidConfig), bev (bev_grid + rasterize_bev of stage 0),
bev_patch_index of the superpoints, point_to_node_partition of the stage-1 points around the
superpoints, and their total. Target on the 2-core dev machine: total median <= 150 ms.
Also prints the process CPU time of the whole pass (all threads) and the 1-minute load average,
because the dev machine is shared: wall times are only comparable at similar load, CPU time is
roughly load-independent.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from ugp_core.data.analytic_scan import analytic_scan
from ugp_core.geometry import (
    BEVConfig,
    PyramidConfig,
    bev_grid,
    bev_patch_index,
    build_pyramid,
    point_to_node_partition,
    rasterize_bev,
)
from ugp_core.preprocess import FINE_STAGE

MAX_POINTS_PER_NODE = 128  # reference patch size (DESIGN.md)


def preprocess_once(points, pyramid_config, bev_config) -> dict[str, float]:
    """One timed pass; returns milliseconds per component."""
    times = {}
    cpu_start = time.process_time()
    start = time.perf_counter()
    pyramid = build_pyramid(points, pyramid_config)
    t1 = time.perf_counter()
    grid = bev_grid(pyramid.points[0], bev_config)
    rasterize_bev(pyramid.points[0], grid)
    t2 = time.perf_counter()
    bev_patch_index(pyramid.points[-1], grid, bev_config.num_poolings)
    t3 = time.perf_counter()
    point_to_node_partition(pyramid.points[FINE_STAGE], pyramid.points[-1], MAX_POINTS_PER_NODE)
    t4 = time.perf_counter()
    times["build_pyramid"] = (t1 - start) * 1e3
    times["bev_grid+rasterize"] = (t2 - t1) * 1e3
    times["bev_patch_index"] = (t3 - t2) * 1e3
    times["partition"] = (t4 - t3) * 1e3
    times["total"] = (t4 - start) * 1e3
    times["total (cpu time)"] = (time.process_time() - cpu_start) * 1e3
    return times


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    points = analytic_scan(args.seed)
    pyramid_config, bev_config = PyramidConfig(), BEVConfig()
    pyramid = build_pyramid(points, pyramid_config)
    sizes = ", ".join(str(len(p)) for p in pyramid.points)
    print(
        f"scan: {len(points)} points; stage sizes: {sizes}; limits {pyramid_config.neighbor_limits}"
    )
    preprocess_once(points, pyramid_config, bev_config)  # warm-up (imports, allocator)
    load_before = os.getloadavg()[0]
    runs = [preprocess_once(points, pyramid_config, bev_config) for _ in range(args.repeats)]
    print(f"1-min load average before / after: {load_before:.2f} / {os.getloadavg()[0]:.2f}")
    print(f"{'component':<20} {'median ms':>10} {'p90 ms':>10}   ({args.repeats} repeats)")
    for name in runs[0]:
        values = np.array([run[name] for run in runs])
        print(f"{name:<20} {np.median(values):>10.1f} {np.percentile(values, 90):>10.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
