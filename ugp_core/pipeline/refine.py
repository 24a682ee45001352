"""Refinement, the last stage: point-to-plane ICP on the two encodings' fine points, verified.

The global estimate (RANSAC, LGR, SC2) rests on point correspondences between 0.6 m patches; ICP
on the clouds themselves, started there, takes the transform from a few tenths of a degree and
decimetres to hundredths. It is kept only when it verifies: the share of source fine points
within the finest radius of a target point (overlap fitness, independent of the correspondences)
must not drop. A wrong global estimate stays wrong (ICP only moves locally) and keeps its own
fitness, so verification never turns a refused answer into an accepted one by itself.

Verification also asks whether the alignment is locked where the scene constrains it least. On a
straight road the weakest translational direction runs along it; a correct alignment loses much
of its fitness when shifted SHARPNESS_SHIFT along that direction (poles, trees and facade edges
stop matching), while the road matched onto itself one stretch further on, where only the
surfaces parallel to the road agree, barely notices (`alignment_sharpness` near 0).

A correct alignment in a scene with little across the road (a tree-lined street, few facades)
can barely notice it too: its ground and the surfaces along the road outnumber the few that pin
it. For such a loose alignment the same shift is also measured on the source points whose
surfaces face that direction (`facing_sharpness`): at a correct alignment they sit at their
best fit, and the shift loses many of them; one stretch off on the same road, a shift gains about
as many as it loses. It needs the source's surface normals, built only for loose alignments (the
corridor search needs them there anyway).

Such an alignment is searched along that direction (`relocate_along_road`, once per registration,
on the fallback chain's answer, ugp_core.matching.corridor_search): when its sharpness is below
CORRIDOR_TRIGGER, the source slides along the weakest direction, and an alignment whose upright
structure overlaps the target's clearly better replaces it, verified afresh.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ugp_core.config import MatchingConfig
from ugp_core.geometry.kdtree import KDTree
from ugp_core.geometry.se3 import apply_transform
from ugp_core.matching.corridor_search import search_corridor
from ugp_core.matching.refinement import (
    TRACKING_MARGIN,
    IcpResult,
    NearestTargets,
    point_to_plane_icp,
)
from ugp_core.pipeline.encoding import Encoding

# Beyond the 0.6 m verification radius, so that surfaces across the direction stop matching, and
# well inside the 5-40 m between scans. Real OS1-64 keyframes (MulRan, 10 m apart): correct
# alignments kept 0.75-0.83 of their fitness after this shift, the road matched onto itself
# 0.95-1.05.
SHARPNESS_SHIFT = 1.0
# On MulRan the wrong answers reached at most 0.065 and the right ones at least 0.161
# (bench/bench_facing_sharpness.py, 40 pairs); simulated right answers go as low as -0.008 (60
# synthetic pairs, 15 of 49 right ones below 0.1: the search keeps them, their structure overlap
# is already the best along the road, and facing_sharpness judges them).
CORRIDOR_TRIGGER = 0.1
# A surface faces the weakest direction when its normal is within 60 deg of it.
FACING_COSINE = 0.5


@dataclass(frozen=True)
class Refinement:
    """transform: (4, 4) float64, the refined one if `applied`, else the global estimate;
    fitness_before / fitness: overlap fitness of the global estimate / of `transform`;
    translation_conditioning: smallest / largest translational eigenvalue of ICP's normal
    equations at `transform`, in [0, 1] (small: a corridor or a plane, one direction barely
    constrained); alignment_sharpness: 1 - (the better fitness of `transform` shifted
    +-SHARPNESS_SHIFT along the weakest direction) / fitness (0 when fitness is 0; near 0: not
    locked along that direction). Measured with refinement off too, as the verification.
    corridor_shift: m that relocate_along_road moved the alignment along the weakest direction
    (0.0: refine_transform's; else fitness_before is the start's and `applied` is set: the search
    ends in ICP). facing_sharpness: facing_sharpness() at `transform` when alignment_sharpness
    < CORRIDOR_TRIGGER, else None (not measured: the alignment is locked overall)."""

    transform: np.ndarray
    applied: bool
    fitness_before: float
    fitness: float
    translation_conditioning: float
    alignment_sharpness: float
    corridor_shift: float = 0.0
    facing_sharpness: float | None = None


def alignment_sharpness(
    source_points: np.ndarray, target_tree: KDTree, icp: IcpResult, radius: float
) -> float:
    """Share of icp.fitness lost by the better of the two shifts of the aligned source
    source_points (N, 3) by +-SHARPNESS_SHIFT along icp.weakest_direction (see the module)."""
    if icp.fitness <= 0.0:
        return 0.0
    moved = apply_transform(np.asarray(source_points, np.float64), icp.transform)
    shifted_fitness = 0.0
    for sign in (1.0, -1.0):
        offset = sign * SHARPNESS_SHIFT * icp.weakest_direction
        distances, _ = target_tree.query(moved + offset, distance_upper_bound=radius)
        shifted_fitness = max(shifted_fitness, float(np.isfinite(distances).mean()))
    return 1.0 - shifted_fitness / icp.fitness


def facing_sharpness(
    source_points: np.ndarray,
    source_normals: np.ndarray,
    target_tree: KDTree,
    icp: IcpResult,
    radius: float,
) -> float:
    """Share of the fit of the source points facing icp.weakest_direction d (|n . d| >=
    FACING_COSINE, n their unit normals source_normals (N, 3) in the source frame) that the
    better of the two shifts by +-SHARPNESS_SHIFT along d loses: 1 - max_s fit(s) / fit(0), fit
    being the share of those points within `radius` of a target point; in (-inf, 1], 0.0 when
    none face d or none of them fit (see the module). source_points: (N, 3)."""
    rotation = icp.transform[:3, :3]
    direction = icp.weakest_direction
    facing = np.abs(np.asarray(source_normals, np.float64) @ (rotation.T @ direction))
    facing_points = np.asarray(source_points, np.float64)[facing >= FACING_COSINE]
    points = apply_transform(facing_points, icp.transform)
    if len(points) == 0:
        return 0.0
    fits = []
    for offset in (0.0, SHARPNESS_SHIFT, -SHARPNESS_SHIFT):
        distances, _ = target_tree.query(points + offset * direction, distance_upper_bound=radius)
        fits.append(float(np.isfinite(distances).mean()))
    if fits[0] <= 0.0:
        return 0.0
    return 1.0 - max(fits[1:]) / fits[0]


def refine_transform(
    source: Encoding, target: Encoding, transform: np.ndarray, matching: MatchingConfig
) -> Refinement:
    """Refine `transform` (source -> target) with matching.refine_radii / refine_iterations
    (0 iterations: verification only). Uses (and on first use builds) target.target_index."""
    transform = np.asarray(transform, np.float64)
    index = target.target_index
    tree, target_points = index.tree, index.tree.data
    source_points = np.asarray(source.fine_points, np.float64)
    radius = matching.refine_radii[-1]
    # One tracker for both runs: the refinement starts where the verification of the start
    # queried, so its first step needs no query.
    nearest = NearestTargets(tree, max(matching.refine_radii) + TRACKING_MARGIN)
    # ICP with no steps is the verification of the start: its fitness and conditioning.
    start = point_to_plane_icp(
        source_points, target_points, transform, (radius,), 0, tree, index.normals, nearest
    )
    kept, applied = start, False
    if matching.refine_iterations > 0:
        result = point_to_plane_icp(
            source_points,
            target_points,
            transform,
            matching.refine_radii,
            matching.refine_iterations,
            tree,
            index.normals,
            nearest,
        )
        if result.fitness > 0.0 and result.fitness >= start.fitness:
            kept, applied = result, True
    sharpness = alignment_sharpness(source_points, tree, kept, radius)
    facing = None
    if sharpness < CORRIDOR_TRIGGER:
        facing = facing_sharpness(source_points, source.target_index.normals, tree, kept, radius)
    return Refinement(
        transform=kept.transform if applied else transform,
        applied=applied,
        fitness_before=start.fitness,
        fitness=kept.fitness,
        translation_conditioning=kept.translation_conditioning,
        alignment_sharpness=sharpness,
        facing_sharpness=facing,
    )


def verification_icp(
    source: Encoding, target: Encoding, transform: np.ndarray, matching: MatchingConfig
) -> IcpResult:
    """ICP with no steps at `transform` (4, 4) on the finest refinement radius: the fitness,
    conditioning and least constrained (weakest) translational direction of that alignment."""
    index = target.target_index
    radius = matching.refine_radii[-1]
    return point_to_plane_icp(
        np.asarray(source.fine_points, np.float64),
        index.tree.data,
        np.asarray(transform, np.float64),
        (radius,),
        0,
        index.tree,
        index.normals,
    )


def relocate_along_road(
    source: Encoding, target: Encoding, transform: np.ndarray, matching: MatchingConfig
) -> Refinement | None:
    """The corridor search (ugp_core.matching.corridor_search) from a refined `transform`
    (4, 4) along its weakest translational direction: the verified Refinement of the moved
    alignment (corridor_shift set, `applied`), or None when it stays. A move is kept only when
    the moved alignment is locked (sharpness >= CORRIDOR_TRIGGER), as the start was not: a better
    structure overlap that still slides is one more place on the same road."""
    index = target.target_index
    start = verification_icp(source, target, transform, matching)
    if start.fitness <= 0.0:
        return None
    search = search_corridor(
        np.asarray(source.fine_points, np.float64),
        source.target_index.normals,
        index.tree,
        index.normals,
        np.asarray(transform, np.float64),
        start.weakest_direction,
        matching.refine_radii,
        matching.refine_iterations,
    )
    if not search.moved:
        return None
    moved = refine_transform(
        source, target, search.transform, replace(matching, refine_iterations=0)
    )
    if moved.alignment_sharpness < CORRIDOR_TRIGGER:
        return None
    return replace(moved, applied=True, fitness_before=start.fitness, corridor_shift=search.shift)
