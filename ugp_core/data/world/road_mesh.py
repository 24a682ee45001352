"""Road geometry: carriageway ribbons, kerbs with raised sidewalks, and median barriers.

Kerbs and sidewalks are cut where they would run across another road's carriageway, so
junctions open up the way real ones do instead of being walled off by kerbs.
"""

from __future__ import annotations

import numpy as np

from ugp_core.data.world.materials import Material
from ugp_core.data.world.mesh import MeshBuilder
from ugp_core.data.world.primitives import extrude_profile
from ugp_core.data.world.roads import ROAD_SAMPLE_SPACING, Road, RoadNetwork
from ugp_core.data.world.terrain import Ground

JUNCTION_CLEARANCE = 0.5  # sidewalk ends this far outside another road's kerb line
JERSEY_BARRIER = np.array(
    [[-0.30, 0.0], [-0.12, 0.32], [-0.08, 0.85], [0.08, 0.85], [0.12, 0.32], [0.30, 0.0]]
)


def true_runs(mask: np.ndarray, min_length: int = 2) -> list[slice]:
    """Slices of consecutive True values in a (K,) bool mask, at least min_length long."""
    padded = np.concatenate([[False], mask, [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [
        slice(a, b) for a, b in zip(edges[::2], edges[1::2], strict=True) if b - a >= min_length
    ]


def _add_sidewalks(
    builder: MeshBuilder, network: RoadNetwork, road_id: int, ground: Ground
) -> None:
    road = network.roads[road_id]
    if road.sidewalk_width <= 0:
        return
    _, normals = road.frames
    hw, sw, kerb = road.half_width, road.sidewalk_width, road.kerb_height
    for side in (1.0, -1.0):
        middle = road.centerline + normals * side * (hw + sw / 2)
        free = (
            network.clearance(middle, exclude=road_id, sidewalks=False, max_distance=50.0)
            > JUNCTION_CLEARANCE
        )
        profile = np.array([[hw, 0.0], [hw, kerb], [hw + sw, kerb], [hw + sw, -0.3]])
        profile[:, 0] *= side
        for run in true_runs(free):
            points = road.centerline[run]
            vertices, triangles = extrude_profile(points, ground.road_height(points), profile)
            builder.add(vertices, triangles, Material.CONCRETE)


def road_meshes(network: RoadNetwork, ground: Ground) -> MeshBuilder:
    """All road surfaces, kerbs, sidewalks and median barriers of the network."""
    builder = MeshBuilder()
    for road_id, road in enumerate(network.roads):
        points = road.centerline
        heights = ground.road_height(points)
        surface = np.array([[-road.half_width, 0.0], [road.half_width, 0.0]])
        builder.add(*extrude_profile(points, heights, surface), Material.ASPHALT)
        _add_sidewalks(builder, network, road_id, ground)
        if road.median_width > 0:
            builder.add(
                *extrude_profile(points, heights, JERSEY_BARRIER, closed=True), Material.CONCRETE
            )
    return builder


def road_side_points(
    road: Road, side: float, offset: float, spacing: tuple[float, float], rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Irregularly spaced points along one side of a road at `offset` beyond its kerb line.

    Returns (P, 2) float64 positions and (P,) float64 headings of the road there; spacing is the
    (low, high) range of gaps in metres (inf = no points).
    """
    if not np.isfinite(spacing[0]):
        return np.zeros((0, 2)), np.zeros(0)
    stations = []
    s = rng.uniform(0.0, spacing[1])
    while s < road.length:
        stations.append(s)
        s += rng.uniform(*spacing)
    index = np.round(np.asarray(stations) / ROAD_SAMPLE_SPACING).astype(np.int64)
    index = np.clip(index, 0, len(road.centerline) - 1)
    tangents, normals = road.frames
    positions = road.centerline[index] + normals[index] * side * (road.half_width + offset)
    return positions, np.arctan2(tangents[index, 1], tangents[index, 0])
