"""Peak memory of one encoder run against its estimate (onnx_encoder.encoder_memory_estimate).

    python -m bench.bench_encoder_memory            # every case, one fresh process each
    python -m bench.bench_encoder_memory CASE       # one case: a JSON line

Each case preprocesses one cloud, resets the process's peak RSS (VmHWM, /proc/self/clear_refs)
and runs the bundled encoder once (1 intra-op thread, arena off as the service runs it); the
increment of VmHWM over the RSS before the run is the run's peak. Cases: `lattice:C[:L]` (C x C
x L cells 5 m apart, 8 points each: many superpoints, few neighbours), `uniform:N:H[:T]` (N points
uniform over 2H x 2H x T m, default 8: a dense volume), `sample:source|target` (the bundled
pair), `analytic:BEAMS:AZIMUTHS` (ugp_core.data.analytic_scan).

Measured on the shared 2-core dev box, the bundled model (stage 6: 0.5 m input grid, neighbour
limits 17 / 39 / 48 / 52 / 56), MiB, peak increment / estimate:
    sample source 253/288, sample target 303/361, analytic 64x2000 337/382,
    analytic 128x2000 407/477, analytic 128x4000 417/483, lattice 19 163/180, 27 289/298,
    20x20x2 664/708, 22x22x2 841/887, 20x20x3 1468/1540, 24x24x3 2324/2403,
    uniform 84 x 84 x 8 m: 20k 539/699, 50k 600/910, 100k 925/1165, 200k 1374/1512,
    350k 1600/1834, 500k 1579/2030; 50 x 50 m: 100k 524/552, 300k 770/755;
    20 x 20 m 200k 148/155, 24 x 24 m 400k 178/206, 40 x 40 m 500k 551/538.
The constants in onnx_encoder are the smallest round ones (grid search over the superpoint-pair,
neighbour-entry and fine-point bytes) for which estimate >= 0.97 x measured on all 24 cases.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np

CASES = (
    "sample:source sample:target analytic:64:2000 analytic:128:2000 analytic:128:4000 "
    "lattice:19 lattice:27 lattice:20:2 lattice:22:2 lattice:20:3 lattice:24:3 "
    "uniform:20000:42 uniform:50000:42 uniform:100000:42 uniform:200000:42 uniform:350000:42 "
    "uniform:500000:42 uniform:100000:25 uniform:300000:25 uniform:200000:10 uniform:400000:12 "
    "uniform:500000:20"
).split()
MIB = 2**20


def _status_bytes(key: str) -> int:
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith(key):
                return int(line.split()[1]) * 1024
    raise KeyError(key)


def _cloud(case: str) -> np.ndarray:
    """(N, 3) float32 cloud of `case` (see the module docstring)."""
    kind, *args = case.split(":")
    if kind == "uniform":
        half, top = float(args[1]), float(args[2]) if len(args) > 2 else 8.0
        rng = np.random.default_rng(5)
        cloud = rng.uniform((-half, -half, 0.0), (half, half, top), size=(int(args[0]), 3))
        return np.round(cloud, 2).astype(np.float32)
    if kind == "lattice":
        cells, layers = int(args[0]), int(args[1]) if len(args) > 1 else 1
        grid = np.meshgrid(np.arange(cells), np.arange(cells), np.arange(layers), indexing="ij")
        centres = np.stack(grid, -1).reshape(-1, 3) * 5.0
        jitter = np.random.default_rng(0).uniform(0.0, 0.6, (len(centres) * 8, 3))
        return (np.repeat(centres, 8, 0) + jitter).astype(np.float32)
    if kind == "sample":
        from ugp_core.assets import sample_pair
        from ugp_core.io import read_points

        pair = sample_pair()
        return read_points(pair.source if args[0] == "source" else pair.target)
    if kind == "analytic":
        from ugp_core.data.analytic_scan import ScanConfig, analytic_scan

        return analytic_scan(0, ScanConfig(num_beams=int(args[0]), num_azimuths=int(args[1])))
    raise ValueError(f"unknown case {case!r}")


def measure(case: str) -> dict:
    """The peak increment of one encoder run on `case`'s cloud and its estimate (MiB)."""
    from ugp_core.assets import bundled_model_path
    from ugp_core.pipeline.onnx_encoder import (
        OnnxEncoder,
        encoder_memory_estimate,
        widest_stage_neighbors,
    )
    from ugp_core.preprocess import preprocess_cloud

    encoder = OnnxEncoder(bundled_model_path(), num_threads=1)
    inputs = preprocess_cloud(_cloud(case), encoder.metadata.config.preprocess)
    before = _status_bytes("VmRSS:")
    with open("/proc/self/clear_refs", "w") as clear:
        clear.write("5")  # VmHWM := VmRSS
    start = time.perf_counter()
    encoder.run(inputs)
    seconds = time.perf_counter() - start
    stage, entries = widest_stage_neighbors(inputs)
    return {
        "case": case,
        "levels": [int(points.shape[0]) for points in inputs.pyramid.points],
        "widest_stage": stage,
        "neighbor_entries": entries,
        "peak_increment_mib": round((_status_bytes("VmHWM:") - before) / MIB, 1),
        "estimate_mib": round(encoder_memory_estimate(inputs) / MIB, 1),
        "encode_s": round(seconds, 1),
    }


def main() -> None:
    if len(sys.argv) > 1:
        print(json.dumps(measure(sys.argv[1])), flush=True)
        return
    for case in CASES:  # a fresh process each: no allocator state carried between cases
        subprocess.run([sys.executable, "-m", "bench.bench_encoder_memory", case], check=True)


if __name__ == "__main__":
    main()
