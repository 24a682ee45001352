"""Simulator benchmark: 64-beam scan throughput and a non-degeneracy check of the worlds.

    python -m bench.bench_simulator [--pairs 25] [--distances 10 30] [--root DATASET/hdl64]

1. Throughput: world generation time and the median time of one hdl64 scan (scans/s).
2. Non-degeneracy: the share of test pairs that a classical pipeline registers: Open3D FPFH +
   RANSAC (voxel 0.3 m, 100k iterations, confidence 0.999, mutual filter off; Open3D's global
   registration recipe for the radii). Worlds of repetitive boxes along straight roads make this
   collapse; a town-like world keeps >= 60 % at 10 m. Pairs come from the "standard" preset's test
   worlds (simulated in memory, only the frames the pairs use), or from the test split of --root.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import open3d as o3d
from tqdm import tqdm

from ugp_core.data.pairs import evenly_spaced, make_pair_indices, relative_transform
from ugp_core.data.sequence import SimulatedDrive, SimulationSpec
from ugp_core.data.splits import PRESETS, split_sequences
from ugp_core.metrics import is_registered, registration_errors

VOXEL = 0.3
NORMAL_RADIUS = 2 * VOXEL
FEATURE_RADIUS = 5 * VOXEL
DISTANCE_THRESHOLD = 1.5 * VOXEL
RANSAC_ITERATIONS = 100_000
RANSAC_CONFIDENCE = 0.999


def _features(points: np.ndarray):
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
    cloud = cloud.voxel_down_sample(VOXEL)
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=NORMAL_RADIUS, max_nn=30))
    fpfh = o3d.pipelines.registration.compute_fpfh_feature(
        cloud, o3d.geometry.KDTreeSearchParamHybrid(radius=FEATURE_RADIUS, max_nn=100)
    )
    return cloud, fpfh


def fpfh_ransac(source: np.ndarray, target: np.ndarray, seed: int = 0) -> np.ndarray:
    """(4, 4) float64 estimate with target ~= T @ source."""
    o3d.utility.random.seed(seed)
    registration = o3d.pipelines.registration
    src, src_fpfh = _features(source)
    tgt, tgt_fpfh = _features(target)
    result = registration.registration_ransac_based_on_feature_matching(
        src,
        tgt,
        src_fpfh,
        tgt_fpfh,
        False,
        DISTANCE_THRESHOLD,
        registration.TransformationEstimationPointToPoint(False),
        3,
        [
            registration.CorrespondenceCheckerBasedOnEdgeLength(0.9),
            registration.CorrespondenceCheckerBasedOnDistance(DISTANCE_THRESHOLD),
        ],
        registration.RANSACConvergenceCriteria(RANSAC_ITERATIONS, RANSAC_CONFIDENCE),
    )
    return np.asarray(result.transformation)


def throughput(num_scans: int) -> None:
    plan = PRESETS["standard"].plans[-1]
    start = time.perf_counter()
    drive = SimulatedDrive(SimulationSpec(plan.style, "hdl64", num_scans + 1, plan.world_seed))
    world_seconds = time.perf_counter() - start
    drive.scan(0)  # the static BVH is built lazily on the first cast
    times, counts = [], []
    for index in range(1, num_scans + 1):
        start = time.perf_counter()
        counts.append(len(drive.scan(index).points))
        times.append(time.perf_counter() - start)
    median = float(np.median(times))
    print(
        f"world generation ({plan.style}, {drive.world.mesh.num_triangles} triangles): "
        f"{world_seconds:.2f} s"
    )
    print(
        f"hdl64 scan: median {median * 1000:.1f} ms over {num_scans} scans -> {1 / median:.1f} "
        f"scans/s (median {int(np.median(counts))} points of {drive.sensor.rays_per_scan} rays)"
    )


class _Scans:
    """Pair source for one test sequence: in-memory simulated drive or a KITTI-layout sequence."""

    def __init__(self, name, poses, read):
        self.name, self.poses, self._read, self._cache = name, poses, read, {}

    def scan(self, index: int) -> np.ndarray:
        if index not in self._cache:
            self._cache[index] = self._read(index)
        return self._cache[index]


def test_sequences(root: str | None, sensor: str) -> list[_Scans]:
    if root is not None:
        return [_Scans(s.name, s.lidar_poses(), s.read_scan) for s in split_sequences(root, "test")]
    sequences = []
    for plan in PRESETS["standard"].plans:
        if plan.split == "test":
            drive = SimulatedDrive(
                SimulationSpec(plan.style, sensor, plan.num_frames, plan.world_seed)
            )
            sequences.append(
                _Scans(plan.sequence, drive.poses, lambda i, d=drive: d.scan(i).points)
            )
    return sequences


def registration_recall(sequences: list[_Scans], distance: float, max_pairs: int) -> None:
    pairs = [(s, i, j) for s in sequences for i, j in make_pair_indices(s.poses, distance)]
    chosen = evenly_spaced(len(pairs), max_pairs)
    registered, rres, rtes = [], [], []
    for k in tqdm(chosen, desc=f"FPFH+RANSAC @ {distance:g} m", unit="pair"):
        sequence, i, j = pairs[k]
        truth = relative_transform(sequence.poses[i], sequence.poses[j])
        estimate = fpfh_ransac(sequence.scan(i), sequence.scan(j), seed=int(k))
        rre, rte = registration_errors(estimate, truth)
        rres.append(rre)
        rtes.append(rte)
        registered.append(is_registered(rre, rte))
    share = float(np.mean(registered))
    print(
        f"FPFH+RANSAC @ {distance:g} m: {share * 100:.1f} % registered "
        f"({int(np.sum(registered))}/{len(chosen)} of {len(pairs)} test pairs), median RRE "
        f"{np.median(rres):.2f} deg, median RTE {np.median(rtes):.2f} m"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--pairs", type=int, default=25, help="pairs per distance (evenly spread)")
    parser.add_argument("--distances", type=float, nargs="+", default=[10.0, 30.0])
    parser.add_argument("--scans", type=int, default=20, help="scans for the throughput median")
    parser.add_argument("--sensor", default="hdl64")
    parser.add_argument(
        "--root", help="KITTI-layout dataset (its test split) instead of simulating"
    )
    args = parser.parse_args(argv)
    throughput(args.scans)
    sequences = test_sequences(args.root, args.sensor)
    for distance in args.distances:
        registration_recall(sequences, distance, args.pairs)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
