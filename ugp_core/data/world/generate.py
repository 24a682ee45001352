"""Procedural world generation: one seed + one style -> a town as a triangle mesh.

Order matters because placement is first come, first served on the occupancy grids: roads, then
buildings, parked vehicles, vegetation and street furniture. Moving vehicles are kept apart from
the static mesh (the ray caster places them per frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ugp_core.data.world.buildings import place_buildings
from ugp_core.data.world.clutter import place_clutter
from ugp_core.data.world.layout import OccupancyGrid
from ugp_core.data.world.materials import Material
from ugp_core.data.world.mesh import MeshBuilder, TriangleMesh
from ugp_core.data.world.road_mesh import road_meshes
from ugp_core.data.world.roads import RoadNetwork, generate_road_network
from ugp_core.data.world.styles import STYLES, WorldStyle
from ugp_core.data.world.terrain import Ground, generate_ground, terrain_mesh
from ugp_core.data.world.vegetation import place_vegetation
from ugp_core.data.world.vehicles import MovingVehicle, place_parked_vehicles, spawn_moving_vehicles

ROUTE_MARGIN = 90.0  # road (and scenery) before the drive starts and after it ends
CORRIDOR_MARGIN = 0.0  # around road corridors (cell quantisation adds up to ~0.7 m)
LANE_MARGIN = -0.5  # kerb grid: lanes only, minus the quantisation allowance
PLACEMENT_REACH = 140.0  # occupancy grid extent beyond the network's bounding box


@dataclass(frozen=True)
class World:
    """A generated scene. mesh: static geometry; drive_start: route station (m) of frame 0."""

    style: WorldStyle
    seed: int
    mesh: TriangleMesh
    network: RoadNetwork
    ground: Ground
    moving_vehicles: tuple[MovingVehicle, ...]
    ego_lane: int
    drive_start: float


def resolve_style(style: str | WorldStyle) -> WorldStyle:
    if isinstance(style, WorldStyle):
        return style
    if style not in STYLES:
        raise ValueError(f"unknown world style {style!r}; expected one of {sorted(STYLES)}")
    return STYLES[style]


def generate_world(style: str | WorldStyle, seed: int, drive_length: float) -> World:
    """Generate a world with a main route long enough for a drive of `drive_length` metres."""
    style = resolve_style(style)
    rng = np.random.default_rng([seed, 0x5EED])
    network = generate_road_network(rng, style.road, drive_length + 2 * ROUTE_MARGIN)
    ground = generate_ground(rng, network, style.terrain, style.road.ditch_depth)

    builder = MeshBuilder()
    builder.add(*terrain_mesh(ground), Material.GROUND)
    builder.extend(road_meshes(network, ground))

    xmin, ymin, xmax, ymax = network.bounds()
    bounds = (
        xmin - PLACEMENT_REACH,
        ymin - PLACEMENT_REACH,
        xmax + PLACEMENT_REACH,
        ymax + PLACEMENT_REACH,
    )
    grid, kerb_grid = OccupancyGrid(bounds), OccupancyGrid(bounds)
    grid.mark_road_corridors(network, CORRIDOR_MARGIN)
    kerb_grid.mark_road_corridors(network, LANE_MARGIN, lanes_only=True)

    lots = place_buildings(rng, network, ground, grid, style.buildings, builder)
    place_parked_vehicles(rng, network, ground, kerb_grid, grid, lots, style.street, builder)
    place_vegetation(rng, network, ground, grid, kerb_grid, style.vegetation, builder)
    place_clutter(rng, network, ground, grid, kerb_grid, lots, style.street, builder)

    ego_lane = int(rng.integers(network.route.lanes_per_direction))
    moving = spawn_moving_vehicles(rng, network, ground, style.street, style.name, ego_lane)
    return World(
        style, seed, builder.build(), network, ground, tuple(moving), ego_lane, ROUTE_MARGIN
    )
