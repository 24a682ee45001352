"""The 5-stage grid pyramid that feeds the KPConv-FPN encoder.

Shapes (S = config.num_stages, N_s = points at stage s, K_s = config.neighbor_limits[s]):
    points[s]       (N_s, 3)        float32  stage 0 = input voxelised at voxel(0); stage s > 0 =
                                             grid_subsample(points[s-1], voxel(s))
    neighbors[s]    (N_s, K_s)      int64    radius(s) neighbours of points[s] in points[s],
                                             nearest first, pad N_s
    subsampling[s]  (N_{s+1}, K_s)  int64    radius(s) neighbours of points[s+1] in points[s],
                                             nearest first, pad N_s
    upsampling[s]   (N_s,)          int64    nearest point of points[s+1] to each of points[s]
for s in [0, S) (neighbors) and [0, S-1) (subsampling, upsampling). Fine level = stage 1, coarse
(superpoints) = stage S-1.

Upsampling is the single nearest coarser point (nearest-neighbour unpooling, as GeoTransformer's
decoder uses only the first upsampling neighbour), so it never needs padding.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from .kdtree import KDTree
from .neighbors import (
    nearest_neighbor_in_tree,
    neighbor_counts_in_tree,
    radius_neighbors_in_tree,
)
from .voxel import grid_subsample

# Calibrated with calibrate_neighbor_limits(percentile=80) on 20 synthetic 64-beam outdoor scans
# (ugp_core/data/analytic_scan.py defaults, seeds 0..19: ground, cars, buildings, poles, trees;
# ~125k points, ~20k at stage 0) at voxel 0.3 m, radius 4.25 x voxel (95th percentile would be
# 61/62/65/67/79). A stand-in until calibration on simulator / KITTI training data.
DEFAULT_NEIGHBOR_LIMITS: tuple[int, ...] = (52, 52, 54, 58, 70)

# Relative margin on the voxel-diagonal bound of the upsampling search (float32 rounding of means).
_UPSAMPLING_SLACK = 1.01


@dataclass(frozen=True)
class PyramidConfig:
    voxel_size: float = 0.3  # stage scale (m): stage s has scale(s) = voxel_size * 2**s
    num_stages: int = 5
    radius_scale: float = 4.25  # neighbour radius of stage s = radius_scale * scale(s)
    neighbor_limits: tuple[int, ...] = DEFAULT_NEIGHBOR_LIMITS  # one per stage (80th percentile)
    # Grid of the input cloud (stage-0 points), m; None = voxel_size. A coarser input grid gives
    # fewer, sparser stage-0 points (the encoder's costliest stage) while every radius and KPConv
    # sigma still follows scale(s), so weights trained at voxel_size carry over.
    input_voxel_size: float | None = None

    def __post_init__(self) -> None:
        if not self.voxel_size > 0:
            raise ValueError(f"voxel_size must be > 0, got {self.voxel_size}")
        if self.num_stages < 1:
            raise ValueError(f"num_stages must be >= 1, got {self.num_stages}")
        if len(self.neighbor_limits) != self.num_stages:
            raise ValueError(
                f"neighbor_limits needs one entry per stage ({self.num_stages}), "
                f"got {len(self.neighbor_limits)}"
            )
        if any(int(k) < 1 for k in self.neighbor_limits):
            raise ValueError(f"neighbor_limits must be >= 1, got {self.neighbor_limits}")
        if self.input_voxel_size is not None and not (
            0 < self.input_voxel_size < 2.0 * self.voxel_size
        ):
            # Stage 1 is grid_subsample(stage 0, 2 * voxel_size): a coarser input grid than that
            # would leave stage 1 no coarser than stage 0.
            raise ValueError(
                f"input_voxel_size must be in (0, {2.0 * self.voxel_size:g}) m (under twice "
                f"voxel_size), got {self.input_voxel_size}"
            )

    def scale(self, s: int) -> float:
        """Length scale (m) of stage s, which its radius and KPConv sigma follow."""
        return self.voxel_size * 2.0**s

    def voxel(self, s: int) -> float:
        """Grid size (m) of stage s: scale(s), but input_voxel_size at stage 0 when set."""
        if s == 0 and self.input_voxel_size is not None:
            return self.input_voxel_size
        return self.scale(s)

    def radius(self, s: int) -> float:
        """Neighbour radius (m) of stage s."""
        return self.radius_scale * self.scale(s)


@dataclass(frozen=True)
class Pyramid:
    points: tuple[np.ndarray, ...]  # S arrays (N_s, 3) float32
    neighbors: tuple[np.ndarray, ...]  # S arrays (N_s, K_s) int64 into points[s], pad = N_s
    subsampling: tuple[np.ndarray, ...]  # S-1 arrays (N_{s+1}, K_s) int64 into points[s], pad = N_s
    upsampling: tuple[np.ndarray, ...]  # S-1 arrays (N_s,) int64: nearest point of points[s+1]


def pyramid_points(points: np.ndarray, config: PyramidConfig) -> tuple[np.ndarray, ...]:
    """The stage point sets alone: S arrays (N_s, 3) float32 (input (N, 3) float32)."""
    stages = [grid_subsample(points, config.voxel(0))]
    for s in range(1, config.num_stages):
        stages.append(grid_subsample(stages[-1], config.voxel(s)))
    return tuple(stages)


def build_pyramid(points: np.ndarray, config: PyramidConfig) -> Pyramid:
    """Voxel pyramid with neighbour, subsampling and upsampling indices (see module docstring).

    points: (N, 3) float32, N >= 1. Returns a Pyramid with S = config.num_stages stages.
    """
    if len(points) == 0:
        raise ValueError("build_pyramid needs at least one point")
    stages = pyramid_points(points, config)
    # One tree per stage, shared by that stage's neighbour, subsampling and upsampling queries.
    trees = [KDTree(p) for p in stages]
    limits = [int(k) for k in config.neighbor_limits]
    neighbors, subsampling = [], []
    for s in range(config.num_stages):
        # neighbors[s] and subsampling[s] search the same tree with the same radius and limit: one
        # query call over both query sets saves a thread fan-out per stage.
        # The trees' float64 copies of the points, so that the queries need no conversion.
        queries = (
            trees[s].data
            if s == config.num_stages - 1
            else np.concatenate([tree.data for tree in trees[s : s + 2]])
        )
        found = radius_neighbors_in_tree(trees[s], queries, config.radius(s), limits[s])
        neighbors.append(found[: len(stages[s])])
        if s < config.num_stages - 1:
            subsampling.append(found[len(stages[s]) :])
    # A stage-s point lies in the stage-(s+1) voxel whose mean is a coarse point, so its nearest
    # coarse point is within that voxel's diagonal: a tight, always-sufficient search bound.
    upsampling = tuple(
        nearest_neighbor_in_tree(
            trees[s + 1],
            trees[s].data,
            search_radius=_UPSAMPLING_SLACK * np.sqrt(3.0) * config.voxel(s + 1),
        )
        for s in range(config.num_stages - 1)
    )
    return Pyramid(
        points=stages,
        neighbors=tuple(neighbors),
        subsampling=tuple(subsampling),
        upsampling=upsampling,
    )


def calibrate_neighbor_limits(
    clouds: Iterable[np.ndarray], config: PyramidConfig, percentile: float = 80.0
) -> tuple[int, ...]:
    """Per-stage neighbour limits: the `percentile` of uncapped radius(s) neighbour counts.

    clouds: iterable of (N, 3) float32 raw clouds (voxelised here exactly as build_pyramid does);
    counts are taken over all points of stage s of all clouds, self included. The percentile uses
    numpy's "higher" method, so each limit is an observed count (>= 1 whenever there is a point).
    Returns S ints >= 1 (config.neighbor_limits is ignored).
    """
    counts: list[list[np.ndarray]] = [[] for _ in range(config.num_stages)]
    for cloud in clouds:
        if len(cloud) == 0:
            continue
        for s, stage in enumerate(pyramid_points(cloud, config)):
            counts[s].append(neighbor_counts_in_tree(KDTree(stage), stage, config.radius(s)))
    limits = []
    for s in range(config.num_stages):
        if not counts[s]:
            raise ValueError("calibrate_neighbor_limits needs at least one non-empty cloud")
        value = np.percentile(np.concatenate(counts[s]), percentile, method="higher")
        limits.append(max(1, int(value)))
    return tuple(limits)
