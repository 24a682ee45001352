"""Refinement, the last stage: point-to-plane ICP on the two encodings' fine points, verified.

The global estimate (RANSAC, LGR, SC2) rests on point correspondences between 0.6 m patches; ICP
on the clouds themselves, started there, takes the transform from a few tenths of a degree and
decimetres to hundredths. It is kept only when it verifies: the share of source fine points
within the finest radius of a target point (overlap fitness, independent of the correspondences)
must not drop. A wrong global estimate stays wrong (ICP only moves locally) and keeps its own
fitness, so verification never turns a refused answer into an accepted one by itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ugp_core.config import MatchingConfig
from ugp_core.geometry.se3 import apply_transform
from ugp_core.matching.refinement import point_to_plane_icp
from ugp_core.pipeline.encoding import Encoding


@dataclass(frozen=True)
class Refinement:
    """transform: (4, 4) float64, the refined one if `applied`, else the global estimate;
    fitness_before / fitness: overlap fitness of the global estimate / of `transform`;
    translation_conditioning: smallest / largest translational eigenvalue of ICP's normal
    equations in [0, 1] (small: a corridor or a plane, one direction barely constrained; None when
    refinement is off)."""

    transform: np.ndarray
    applied: bool
    fitness_before: float
    fitness: float
    translation_conditioning: float | None


def overlap_fitness(
    source_points: np.ndarray, target_tree: cKDTree, transform: np.ndarray, radius: float
) -> float:
    """Share of source_points (N, 3) within `radius` of a target point under transform (4, 4)."""
    moved = apply_transform(np.asarray(source_points, np.float64), transform)
    distances, _ = target_tree.query(moved, distance_upper_bound=radius)
    return float(np.isfinite(distances).mean()) if len(moved) else 0.0


def refine_transform(
    source: Encoding, target: Encoding, transform: np.ndarray, matching: MatchingConfig
) -> Refinement:
    """Refine `transform` (source -> target) with matching.refine_radii / refine_iterations
    (0 iterations: verification only)."""
    transform = np.asarray(transform, np.float64)
    radius = matching.refine_radii[-1]
    target_points = np.asarray(target.fine_points, np.float64)
    tree = cKDTree(target_points)
    before = overlap_fitness(source.fine_points, tree, transform, radius)
    if matching.refine_iterations == 0:
        return Refinement(transform, False, before, before, None)
    result = point_to_plane_icp(
        source.fine_points,
        target_points,
        transform,
        matching.refine_radii,
        matching.refine_iterations,
        target_tree=tree,
    )
    if result.fitness > 0.0 and result.fitness >= before:
        return Refinement(
            result.transform, True, before, result.fitness, result.translation_conditioning
        )
    return Refinement(transform, False, before, before, result.translation_conditioning)
