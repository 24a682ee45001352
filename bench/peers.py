"""What a user would pick instead of UGP, behind the same encode/match interface as ours, so the
benchmark runs every method on the same pairs through the same evaluation code.

- Open3D FPFH + RANSAC: voxel 0.3 m, normals within 2 voxels (30 neighbours), FPFH within 5
  voxels (100 neighbours), mutual feature matching, RANSAC on 3-point samples with edge-length
  (0.9) and distance (0.6 m, LGR's acceptance radius) checks, up to 100k or 1M iterations at
  0.999 confidence (Open3D stops earlier once that confidence is reached).
- KISS-Matcher (`kiss_matcher.KISSMatcher(KISSMatcherConfig(0.3)).estimate(src, tgt)`): its own
  voxelisation, FasterPFH features, graph-theoretic outlier pruning and GNC solver.

Bench-only: open3d and kiss_matcher come from the `bench` extra and are imported here only.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ugp_core.pipeline import Registration

VOXEL_SIZE_M = 0.3
NORMAL_RADIUS_VOXELS = 2.0
NORMAL_MAX_NEIGHBORS = 30
FPFH_RADIUS_VOXELS = 5.0
FPFH_MAX_NEIGHBORS = 100
RANSAC_DISTANCE_M = 0.6
RANSAC_EDGE_LENGTH_RATIO = 0.9
RANSAC_CONFIDENCE = 0.999
MIN_INLIERS_OK = 3  # a rigid fit needs 3 consistent correspondences


@dataclass(frozen=True)
class FPFHEncoding:
    cloud: object  # open3d.geometry.PointCloud, voxelised, with normals
    features: object  # open3d.pipelines.registration.Feature, (33, N)
    num_points: int

    @property
    def nbytes(self) -> int:
        return self.num_points * (3 + 3 + 33) * 8


class FPFHRansacPeer:
    """Open3D FPFH features + RANSAC on feature correspondences."""

    def __init__(
        self, max_iterations: int, voxel_size: float = VOXEL_SIZE_M, seed: int = 0
    ) -> None:
        import open3d as o3d

        self.o3d = o3d
        self.max_iterations = max_iterations
        self.voxel_size = voxel_size
        self.seed = seed
        self.name = (
            f"FPFH+RANSAC {max_iterations // 1000}k"
            if max_iterations < 1_000_000
            else (f"FPFH+RANSAC {max_iterations // 1_000_000}M")
        )

    def encode(self, points: np.ndarray) -> FPFHEncoding:
        """points: (N, 3) float32 -> voxelised cloud with normals and FPFH features."""
        o3d = self.o3d
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
        cloud = cloud.voxel_down_sample(self.voxel_size)
        cloud.estimate_normals(
            o3d.geometry.KDTreeSearchParamHybrid(
                radius=NORMAL_RADIUS_VOXELS * self.voxel_size, max_nn=NORMAL_MAX_NEIGHBORS
            )
        )
        features = o3d.pipelines.registration.compute_fpfh_feature(
            cloud,
            o3d.geometry.KDTreeSearchParamHybrid(
                radius=FPFH_RADIUS_VOXELS * self.voxel_size, max_nn=FPFH_MAX_NEIGHBORS
            ),
        )
        return FPFHEncoding(cloud, features, len(cloud.points))

    def match(
        self,
        source: FPFHEncoding,
        target: FPFHEncoding,
        estimator: str = "ransac",
        return_correspondences: bool = False,
        refine: bool = True,  # unused: the peer runs its own pipeline end to end
        fallback: bool = True,  # unused: the peer has one estimator
    ) -> Registration:
        registration = self.o3d.pipelines.registration
        self.o3d.utility.random.seed(self.seed)
        start = time.perf_counter()
        result = registration.registration_ransac_based_on_feature_matching(
            source.cloud,
            target.cloud,
            source.features,
            target.features,
            True,
            RANSAC_DISTANCE_M,
            registration.TransformationEstimationPointToPoint(False),
            3,
            [
                registration.CorrespondenceCheckerBasedOnEdgeLength(RANSAC_EDGE_LENGTH_RATIO),
                registration.CorrespondenceCheckerBasedOnDistance(RANSAC_DISTANCE_M),
            ],
            registration.RANSACConvergenceCriteria(self.max_iterations, RANSAC_CONFIDENCE),
        )
        inlier_pairs = np.asarray(result.correspondence_set)
        correspondences = None
        if return_correspondences and len(inlier_pairs):
            src = np.asarray(source.cloud.points)[inlier_pairs[:, 0]]
            tgt = np.asarray(target.cloud.points)[inlier_pairs[:, 1]]
            correspondences = np.hstack([src, tgt]).astype(np.float32)
        return Registration(
            transform=np.asarray(result.transformation, np.float64),
            ok=len(inlier_pairs) >= MIN_INLIERS_OK,
            confidence=float(result.fitness),
            inliers=len(inlier_pairs),
            num_correspondences=len(inlier_pairs),
            estimator="ransac",
            timings_ms={"ransac": (time.perf_counter() - start) * 1e3},
            correspondences=correspondences,
        )


@dataclass(frozen=True)
class PointsEncoding:
    points: np.ndarray  # (N, 3) float32

    @property
    def nbytes(self) -> int:
        return int(self.points.nbytes)


class KissMatcherPeer:
    """KISS-Matcher: does all of its work in estimate(), so encode keeps the points."""

    def __init__(self, voxel_size: float = VOXEL_SIZE_M) -> None:
        import kiss_matcher

        self.kiss_matcher = kiss_matcher
        self.voxel_size = voxel_size
        self.name = "KISS-Matcher"

    def encode(self, points: np.ndarray) -> PointsEncoding:
        return PointsEncoding(np.ascontiguousarray(points, dtype=np.float32))

    def match(
        self,
        source: PointsEncoding,
        target: PointsEncoding,
        estimator: str = "kiss",
        return_correspondences: bool = False,
        refine: bool = True,  # unused: the peer runs its own pipeline end to end
        fallback: bool = True,  # unused: the peer has one estimator
    ) -> Registration:
        km = self.kiss_matcher
        matcher = km.KISSMatcher(km.KISSMatcherConfig(self.voxel_size))
        start = time.perf_counter()
        solution = matcher.estimate(source.points, target.points)
        transform = np.eye(4)
        transform[:3, :3] = np.asarray(solution.rotation, np.float64)
        transform[:3, 3] = np.asarray(solution.translation, np.float64).reshape(3)
        inliers = int(matcher.get_num_final_inliers())
        correspondences = None
        if return_correspondences:
            # The initial matches as two aligned keypoint lists (row i of one matches row i of the
            # other).
            src_keypoints, tgt_keypoints = matcher.get_keypoints_from_initial_matching()
            src = np.asarray(src_keypoints, np.float32).reshape(-1, 3)
            tgt = np.asarray(tgt_keypoints, np.float32).reshape(-1, 3)
            if len(src) and len(src) == len(tgt):
                correspondences = np.hstack([src, tgt])
        return Registration(
            transform=transform,
            ok=bool(solution.valid) and inliers >= MIN_INLIERS_OK,
            confidence=float(solution.valid),
            inliers=inliers,
            num_correspondences=len(matcher.get_initial_correspondences()),
            estimator="kiss",
            timings_ms={"estimate": (time.perf_counter() - start) * 1e3},
            correspondences=correspondences,
        )


PEER_FACTORIES = {
    "fpfh-100k": lambda: FPFHRansacPeer(100_000),
    "fpfh-1m": lambda: FPFHRansacPeer(1_000_000),
    "kiss": KissMatcherPeer,
}
