"""Trees (trunk + irregular crown), conifers and bushes: street rows, scattered trees, forests.

Crowns are unions of randomly modulated blobs, so every tree has its own silhouette; conifers are
tapered blobs. Foliage is porous to the ray caster (see materials), trunks are solid. Ranges drawn
inside tree_parts / bush_parts are real-world sizes in metres.
"""

from __future__ import annotations

import numpy as np

from ugp_core.data.world.layout import OccupancyGrid, disk_samples
from ugp_core.data.world.materials import Material
from ugp_core.data.world.mesh import MeshBuilder
from ugp_core.data.world.primitives import blob_local, frustum_local
from ugp_core.data.world.road_mesh import road_side_points
from ugp_core.data.world.roads import POINT_CHECK_REACH, RoadNetwork
from ugp_core.data.world.styles import VegetationStyle
from ugp_core.data.world.terrain import Ground

TRUNK_CLEARANCE = 1.0  # free radius a tree needs on the occupancy grid
BUSH_CLEARANCE = 0.8
SCATTER_REACH = 80.0  # no vegetation farther than this from any road (out of sight)
FOREST_RADIUS = (15.0, 40.0)
FOREST_SPACING = 5.0  # mean distance between forest trees (m)
STREET_TREE_OFFSET = 0.9  # beyond the kerb line, inside the sidewalk
VERGE_TREE_OFFSET = (3.0, 6.0)  # beyond the road edge where there is no sidewalk
FOREST_GAP = (2.0, 20.0)  # between the road corridor and a forest patch's edge


def tree_parts(rng: np.random.Generator, conifer: bool) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """Local-frame parts of one tree standing on z = 0: trunk and crown blobs."""
    parts = []
    if conifer:
        height = rng.uniform(6.0, 18.0)
        radius = height * rng.uniform(0.15, 0.25)
        trunk_top = rng.uniform(0.5, 1.8)
        crown_height = height - trunk_top
        vertices, faces = blob_local((radius, radius, crown_height / 2), rng, roughness=0.12)
        taper = 1.0 - 0.85 * (vertices[:, 2] / crown_height + 0.5)
        vertices[:, :2] *= taper[:, None]
        vertices[:, 2] += trunk_top + crown_height / 2
        parts.append((vertices, faces, Material.FOLIAGE))
        trunk_radius = rng.uniform(0.12, 0.3)
        parts.append(
            (
                *frustum_local(
                    trunk_radius,
                    trunk_radius * 0.5,
                    -0.3,
                    trunk_top + crown_height * 0.6,
                    segments=7,
                ),
                Material.BARK,
            )
        )
        return parts
    trunk_height = rng.uniform(1.8, 4.5)
    crown = rng.uniform(1.5, 4.5)
    trunk_radius = rng.uniform(0.1, 0.35) * (0.6 + crown / 4.5)
    vertical = crown * rng.uniform(0.7, 1.3)
    centre_z = trunk_height + vertical * 0.85
    for lobe in range(int(rng.integers(1, 4))):
        scale = 1.0 if lobe == 0 else rng.uniform(0.5, 0.8)
        offset = np.zeros(3) if lobe == 0 else rng.normal(0.0, crown * 0.4, 3)
        radii = (
            crown * scale * rng.uniform(0.8, 1.2),
            crown * scale * rng.uniform(0.8, 1.2),
            vertical * scale,
        )
        vertices, faces = blob_local(radii, rng, roughness=0.25)
        vertices += offset + (0.0, 0.0, centre_z)
        parts.append((vertices, faces, Material.FOLIAGE))
    parts.append(
        (
            *frustum_local(trunk_radius, trunk_radius * 0.7, -0.3, centre_z, segments=7),
            Material.BARK,
        )
    )
    return parts


def bush_parts(rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray, int]]:
    radius = rng.uniform(0.5, 1.6)
    height = rng.uniform(0.4, 1.2)
    vertices, faces = blob_local(
        (radius, radius * rng.uniform(0.6, 1.0), height), rng, roughness=0.3, subdivisions=1
    )
    vertices[:, 2] += height * 0.5
    return [(vertices, faces, Material.FOLIAGE)]


def _plant(builder: MeshBuilder, parts: list, x: float, y: float, z: float, yaw: float) -> None:
    c, s = np.cos(yaw), np.sin(yaw)
    for vertices, faces, material in parts:
        placed = vertices.copy()
        placed[:, :2] = vertices[:, :2] @ np.array([[c, s], [-s, c]]) + (x, y)
        placed[:, 2] += z
        builder.add(placed, faces, material)


def _scatter(rng: np.random.Generator, network: RoadNetwork, density: float) -> np.ndarray:
    """(P, 2) uniform random points within SCATTER_REACH of the roads, `density` per 1000 m^2."""
    xmin, ymin, xmax, ymax = network.bounds()
    xmin, ymin, xmax, ymax = (
        xmin - SCATTER_REACH,
        ymin - SCATTER_REACH,
        xmax + SCATTER_REACH,
        ymax + SCATTER_REACH,
    )
    count = rng.poisson(density * (xmax - xmin) * (ymax - ymin) / 1000.0)
    points = rng.uniform((xmin, ymin), (xmax, ymax), size=(count, 2))
    clearance = network.clearance(points, max_distance=SCATTER_REACH + 30.0)
    return points[(clearance > 1.0) & (clearance < SCATTER_REACH)]


def _forest_points(
    rng: np.random.Generator, network: RoadNetwork, patches_per_km: float
) -> np.ndarray:
    total_length = sum(road.length for road in network.roads)
    points = []
    for _ in range(rng.poisson(patches_per_km * total_length / 1000.0)):
        road = network.roads[int(rng.integers(len(network.roads)))]
        k = int(rng.integers(len(road.centerline)))
        radius = rng.uniform(*FOREST_RADIUS)
        side = rng.choice([-1.0, 1.0])
        offset = road.corridor_half_width + radius + rng.uniform(*FOREST_GAP)
        centre = road.centerline[k] + road.frames[1][k] * side * offset
        count = int(np.pi * radius**2 / FOREST_SPACING**2)
        angles, radii = rng.uniform(0, 2 * np.pi, count), radius * np.sqrt(rng.random(count))
        points.append(centre + np.column_stack([np.cos(angles), np.sin(angles)]) * radii[:, None])
    return np.concatenate(points) if points else np.zeros((0, 2))


def place_vegetation(
    rng: np.random.Generator,
    network: RoadNetwork,
    ground: Ground,
    grid: OccupancyGrid,
    kerb_grid: OccupancyGrid,
    style: VegetationStyle,
    builder: MeshBuilder,
) -> None:
    """Street tree rows on sidewalks or verges, scattered trees and bushes, forest patches."""
    for road_id, road in enumerate(network.roads):
        for side in (1.0, -1.0):
            if rng.random() >= style.street_tree_probability:
                continue
            offset = (
                STREET_TREE_OFFSET if road.sidewalk_width > 0 else rng.uniform(*VERGE_TREE_OFFSET)
            )
            positions, _ = road_side_points(road, side, offset, style.street_tree_spacing, rng)
            conifer_row = rng.random() < style.conifer_fraction * 0.5
            clear = (
                network.clearance(
                    positions, exclude=road_id, sidewalks=False, max_distance=POINT_CHECK_REACH
                )
                > 1.0
            )
            heights = ground.height(positions)
            for (x, y), z, free in zip(positions, heights, clear, strict=True):
                footprint = disk_samples(x, y, TRUNK_CLEARANCE)
                if free and kerb_grid.try_place(footprint):
                    grid.mark(footprint)
                    _plant(
                        builder, tree_parts(rng, conifer_row), x, y, z, rng.uniform(0, 2 * np.pi)
                    )
    trees = np.concatenate(
        [
            _scatter(rng, network, style.scattered_tree_density),
            _forest_points(rng, network, style.forest_patches_per_km),
        ]
    )
    for (x, y), z in zip(trees, ground.height(trees), strict=True):
        if grid.try_place(disk_samples(x, y, TRUNK_CLEARANCE)):
            conifer = rng.random() < style.conifer_fraction
            _plant(builder, tree_parts(rng, conifer), x, y, z, rng.uniform(0, 2 * np.pi))
    bushes = _scatter(rng, network, style.bush_density)
    for (x, y), z in zip(bushes, ground.height(bushes), strict=True):
        if grid.try_place(disk_samples(x, y, BUSH_CLEARANCE)):
            _plant(builder, bush_parts(rng), x, y, z, rng.uniform(0, 2 * np.pi))
