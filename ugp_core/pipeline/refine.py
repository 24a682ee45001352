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
from ugp_core.matching.refinement import point_to_plane_icp, surface_normals
from ugp_core.pipeline.encoding import Encoding


@dataclass(frozen=True)
class Refinement:
    """transform: (4, 4) float64, the refined one if `applied`, else the global estimate;
    fitness_before / fitness: overlap fitness of the global estimate / of `transform`;
    translation_conditioning: smallest / largest translational eigenvalue of ICP's normal
    equations at `transform`, in [0, 1] (small: a corridor or a plane, one direction barely
    constrained); measured with refinement off too, as part of the verification."""

    transform: np.ndarray
    applied: bool
    fitness_before: float
    fitness: float
    translation_conditioning: float


def refine_transform(
    source: Encoding, target: Encoding, transform: np.ndarray, matching: MatchingConfig
) -> Refinement:
    """Refine `transform` (source -> target) with matching.refine_radii / refine_iterations
    (0 iterations: verification only)."""
    transform = np.asarray(transform, np.float64)
    target_points = np.asarray(target.fine_points, np.float64)
    tree = cKDTree(target_points)
    normals = surface_normals(target_points, tree)
    # ICP with no steps is the verification of the start: its fitness and conditioning.
    start = point_to_plane_icp(
        source.fine_points, target_points, transform, matching.refine_radii[-1:], 0, tree, normals
    )
    if matching.refine_iterations == 0:
        return Refinement(
            transform, False, start.fitness, start.fitness, start.translation_conditioning
        )
    result = point_to_plane_icp(
        source.fine_points,
        target_points,
        transform,
        matching.refine_radii,
        matching.refine_iterations,
        tree,
        normals,
    )
    if result.fitness > 0.0 and result.fitness >= start.fitness:
        return Refinement(
            result.transform, True, start.fitness, result.fitness, result.translation_conditioning
        )
    return Refinement(
        transform, False, start.fitness, start.fitness, start.translation_conditioning
    )
