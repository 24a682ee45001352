"""Street furniture and boundaries: lamps, signs, traffic lights, bins, benches, bollards,
utility poles, rocks, lot fences / walls / hedges, field fences, guardrails and noise walls.

Thin vertical structures (poles, posts) are what registration features latch onto in real scans,
so they are placed irregularly along every road, never on a fixed grid. Ranges drawn inside the
object functions are real-world sizes in metres (a street lamp is 6-10 m tall, and so on).
"""

from __future__ import annotations

import numpy as np

from ugp_core.data.world.buildings import Lot
from ugp_core.data.world.layout import OccupancyGrid, disk_samples
from ugp_core.data.world.materials import Material
from ugp_core.data.world.mesh import MeshBuilder, place_local
from ugp_core.data.world.primitives import blob_local, box, extrude_profile, frustum_local
from ugp_core.data.world.road_mesh import road_side_points, true_runs
from ugp_core.data.world.roads import POINT_CHECK_REACH, RoadNetwork
from ugp_core.data.world.styles import StreetStyle
from ugp_core.data.world.terrain import Ground

POLE_OFFSET = 0.45  # beyond the kerb line, on the sidewalk
VERGE_OFFSET = {"lamp": 1.5, "sign": 1.2}  # beyond the road edge where there is no sidewalk
UTILITY_POLE_OFFSET = (2.0, 4.0)
GUARDRAIL_OFFSET = 0.8  # beyond the carriageway edge
NOISE_WALL_OFFSET = (4.0, 8.0)
FIELD_FENCE_OFFSET = (4.0, 14.0)
LOT_FENCE_SETBACK = (1.0, 2.0)  # in front of the building line
GATE_WIDTH = 3.5
BARRIER_STRETCH = (0.3, 1.0)  # share of a road's length a guardrail / wall / fence runs along


def _pole(
    builder: MeshBuilder,
    x: float,
    y: float,
    z: float,
    height: float,
    radius: float,
    material: int = Material.METAL,
) -> None:
    vertices, faces = frustum_local(radius, radius * 0.7, -0.3, height, segments=6)
    builder.add(vertices + (x, y, z), faces, material)


def street_lamp(
    builder: MeshBuilder,
    rng: np.random.Generator,
    x: float,
    y: float,
    z: float,
    towards_road: float,
) -> None:
    height = rng.uniform(6.0, 10.0)
    _pole(builder, x, y, z, height, rng.uniform(0.09, 0.15))
    arm = rng.uniform(1.0, 2.5)
    builder.add(
        *box(
            x + np.cos(towards_road) * arm / 2,
            y + np.sin(towards_road) * arm / 2,
            z + height - 0.15,
            arm,
            0.12,
            0.15,
            towards_road,
        ),
        Material.METAL,
    )
    builder.add(
        *box(
            x + np.cos(towards_road) * arm,
            y + np.sin(towards_road) * arm,
            z + height - 0.35,
            0.7,
            0.3,
            0.2,
            towards_road,
        ),
        Material.METAL,
    )


def road_sign(
    builder: MeshBuilder, rng: np.random.Generator, x: float, y: float, z: float, facing: float
) -> None:
    height = rng.uniform(2.2, 3.2)
    _pole(builder, x, y, z, height, 0.04)
    size = rng.uniform(0.5, 0.9)
    if rng.random() < 0.5:
        builder.add(*box(x, y, z + height - size, 0.04, size, size, facing), Material.METAL)
    else:  # round or triangular plate ~ a thin disc
        vertices, faces = frustum_local(size / 2, size / 2, -0.02, 0.02, segments=8)
        vertices = place_local(vertices[:, [2, 0, 1]], x, y, z + height - size / 2, facing)
        builder.add(vertices, faces, Material.METAL)


def traffic_light(
    builder: MeshBuilder,
    rng: np.random.Generator,
    x: float,
    y: float,
    z: float,
    towards_road: float,
) -> None:
    height = rng.uniform(4.5, 6.0)
    _pole(builder, x, y, z, height, 0.1)
    reach = rng.uniform(2.0, 5.0)
    cx, cy = x + np.cos(towards_road) * reach / 2, y + np.sin(towards_road) * reach / 2
    builder.add(*box(cx, cy, z + height - 0.2, reach, 0.15, 0.15, towards_road), Material.METAL)
    builder.add(
        *box(
            x + np.cos(towards_road) * reach,
            y + np.sin(towards_road) * reach,
            z + height - 1.2,
            0.35,
            0.35,
            1.0,
            towards_road,
        ),
        Material.METAL,
    )


def furniture(
    builder: MeshBuilder, rng: np.random.Generator, x: float, y: float, z: float, yaw: float
) -> None:
    kind = rng.choice(["bin", "bench", "bollard", "box", "planter", "hydrant"])
    if kind == "bench":
        builder.add(*box(x, y, z + 0.4, 1.8, 0.5, 0.08, yaw), Material.WOOD)
        builder.add(*box(x, y, z, 1.6, 0.35, 0.4, yaw), Material.METAL)
    elif kind in ("bin", "bollard", "hydrant"):
        radius, height = {"bin": (0.3, 1.0), "bollard": (0.1, 0.9), "hydrant": (0.15, 0.75)}[kind]
        _pole(builder, x, y, z, height, radius)
    else:
        size = rng.uniform(0.6, 1.4, 3)
        builder.add(
            *box(x, y, z - 0.1, size[0], size[1], size[2], yaw),
            Material.FOLIAGE if kind == "planter" and rng.random() < 0.5 else Material.CONCRETE,
        )


def _boundary(
    builder: MeshBuilder, rng: np.random.Generator, line: np.ndarray, heights: np.ndarray, kind: str
) -> None:
    """Fence (posts + rails), wall or hedge along a (K, 2) polyline with (K,) ground heights."""
    if kind == "wall":
        height, thick = rng.uniform(0.6, 2.4), rng.uniform(0.15, 0.35)
        profile = np.array([[-thick, -0.3], [-thick, height], [thick, height], [thick, -0.3]]) / [
            2,
            1,
        ]
        builder.add(*extrude_profile(line, heights, profile, closed=True), Material.CONCRETE)
    elif kind == "hedge":
        height, thick = rng.uniform(0.8, 2.2), rng.uniform(0.6, 1.2)
        profile = np.array(
            [[-thick, -0.3], [-thick * 0.8, height], [thick * 0.8, height], [thick, -0.3]]
        ) / [2, 1]
        builder.add(*extrude_profile(line, heights, profile, closed=True), Material.FOLIAGE)
    else:
        height, spacing = rng.uniform(0.9, 1.8), rng.uniform(2.0, 3.5)
        cumulative = np.concatenate(
            [[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))]
        )
        for station in np.arange(0.0, cumulative[-1], spacing):
            k = min(int(np.searchsorted(cumulative, station)), len(line) - 1)
            _pole(builder, line[k, 0], line[k, 1], heights[k], height, 0.05, Material.WOOD)
        for rail in (0.45, 0.9):
            profile = np.array([[0.0, height * rail], [0.0, height * rail + 0.1]])
            builder.add(*extrude_profile(line, heights, profile), Material.WOOD)


def _lot_boundaries(
    builder: MeshBuilder,
    rng: np.random.Generator,
    ground: Ground,
    grid: OccupancyGrid,
    lots: list[Lot],
    style: StreetStyle,
) -> None:
    for lot in lots:
        if rng.random() >= style.fence_probability:
            continue
        c, s = np.cos(lot.yaw), np.sin(lot.yaw)
        along, away = np.array([c, s]), np.array([-s, c])
        front = lot.origin - away * rng.uniform(*LOT_FENCE_SETBACK)
        gate = rng.uniform(-0.3, 0.2) * lot.frontage
        for u0, u1 in ((-lot.frontage / 2, gate), (gate + GATE_WIDTH, lot.frontage / 2)):
            if u1 - u0 < 2.0:
                continue
            line = front + np.linspace(u0, u1, max(int(u1 - u0), 2))[:, None] * along
            if grid.try_place(line):
                _boundary(
                    builder,
                    rng,
                    line,
                    ground.height(line),
                    str(rng.choice(["fence", "wall", "hedge"])),
                )


def _side_objects(
    builder: MeshBuilder,
    rng: np.random.Generator,
    network: RoadNetwork,
    ground: Ground,
    kerb_grid: OccupancyGrid,
    style: StreetStyle,
) -> None:
    """Objects standing just beyond the kerb of every road: lamps, signs, furniture, poles."""
    for road_id, road in enumerate(network.roads):
        sidewalk = road.sidewalk_width
        for side in (1.0, -1.0):
            placements = [
                (
                    street_lamp,
                    style.lamp_spacing,
                    POLE_OFFSET if sidewalk else VERGE_OFFSET["lamp"],
                    0.4,
                ),
                (
                    road_sign,
                    style.sign_spacing,
                    POLE_OFFSET if sidewalk else VERGE_OFFSET["sign"],
                    0.3,
                ),
                (_utility_pole, style.utility_pole_spacing, rng.uniform(*UTILITY_POLE_OFFSET), 0.4),
            ]
            if style.furniture_density > 0 and sidewalk > 0:
                gap = 1.0 / style.furniture_density
                placements.append(
                    (furniture, (gap * 0.3, gap * 1.7), rng.uniform(0.5, sidewalk), 0.5)
                )
            for place, spacing, offset, radius in placements:
                positions, headings = road_side_points(road, side, offset, spacing, rng)
                clear = (
                    network.clearance(
                        positions, exclude=road_id, sidewalks=False, max_distance=POINT_CHECK_REACH
                    )
                    > 1.0
                )
                heights = ground.height(positions)
                for (x, y), z, heading, free in zip(
                    positions, heights, headings, clear, strict=True
                ):
                    if free and kerb_grid.try_place(disk_samples(x, y, radius)):
                        place(builder, rng, x, y, z, heading - side * np.pi / 2)


def _utility_pole(
    builder: MeshBuilder,
    rng: np.random.Generator,
    x: float,
    y: float,
    z: float,
    towards_road: float,
) -> None:
    height = rng.uniform(8.0, 11.0)
    _pole(builder, x, y, z, height, rng.uniform(0.12, 0.18), Material.WOOD)
    builder.add(*box(x, y, z + height - 0.8, 0.12, 2.0, 0.12, towards_road), Material.WOOD)


def _junction_lights(
    builder: MeshBuilder,
    rng: np.random.Generator,
    network: RoadNetwork,
    ground: Ground,
    kerb_grid: OccupancyGrid,
) -> None:
    route = network.route
    if route.sidewalk_width <= 0:
        return
    for centre in network.junctions:
        for _ in range(int(rng.integers(0, 4))):
            angle = rng.uniform(0, 2 * np.pi)
            xy = centre + np.array([np.cos(angle), np.sin(angle)]) * (route.half_width + 1.0) * 1.5
            clear = (
                network.clearance(xy[None], sidewalks=False, max_distance=POINT_CHECK_REACH)[0]
                > 0.3
            )
            if clear and kerb_grid.try_place(disk_samples(*xy, 0.4)):
                z = float(ground.height(xy[None])[0])
                traffic_light(builder, rng, xy[0], xy[1], z, angle + np.pi)


def _road_barriers(
    builder: MeshBuilder,
    rng: np.random.Generator,
    network: RoadNetwork,
    ground: Ground,
    grid: OccupancyGrid,
    style: StreetStyle,
) -> None:
    """Guardrails, noise walls and field fences running along stretches of road."""
    for road in network.roads:
        _, normals = road.frames
        for side in (1.0, -1.0):
            for kind, probability, offset in (
                ("guardrail", style.guardrail_probability, road.half_width + GUARDRAIL_OFFSET),
                (
                    "noise_wall",
                    style.noise_wall_probability,
                    road.half_width + rng.uniform(*NOISE_WALL_OFFSET),
                ),
                (
                    "field",
                    style.field_fence_probability,
                    road.corridor_half_width + rng.uniform(*FIELD_FENCE_OFFSET),
                ),
            ):
                if rng.random() >= probability:
                    continue
                length = int(rng.uniform(*BARRIER_STRETCH) * len(road.centerline))
                start = int(rng.integers(0, len(road.centerline) - length + 1))
                stretch = (
                    road.centerline[start : start + length]
                    + normals[start : start + length] * side * offset
                )
                free = network.clearance(stretch, sidewalks=False, max_distance=60.0) > 0.5
                for run in true_runs(free, min_length=4):
                    _barrier(builder, rng, grid, ground, stretch[run], kind, side)


def _barrier(
    builder: MeshBuilder,
    rng: np.random.Generator,
    grid: OccupancyGrid,
    ground: Ground,
    line: np.ndarray,
    kind: str,
    side: float,
) -> None:
    if kind == "guardrail":
        heights = ground.road_height(line)
        profile = np.array([[0.0, 0.45], [side * 0.05, 0.6], [0.0, 0.75]])
        builder.add(*extrude_profile(line, heights, profile), Material.METAL)
        for k in range(0, len(line), 2):
            _pole(builder, line[k, 0], line[k, 1], heights[k], 0.7, 0.06)
    elif kind == "noise_wall":
        height = rng.uniform(2.5, 5.0)
        profile = np.array([[-0.15, -0.5], [-0.15, height], [0.15, height], [0.15, -0.5]])
        builder.add(
            *extrude_profile(line, ground.height(line), profile, closed=True), Material.CONCRETE
        )
    elif grid.try_place(line):
        _boundary(builder, rng, line, ground.height(line), "fence")


def _rocks(
    builder: MeshBuilder,
    rng: np.random.Generator,
    network: RoadNetwork,
    ground: Ground,
    grid: OccupancyGrid,
    density: float,
) -> None:
    xmin, ymin, xmax, ymax = network.bounds()
    count = rng.poisson(density * (xmax - xmin + 120) * (ymax - ymin + 120) / 1000.0)
    for x, y in rng.uniform((xmin - 60, ymin - 60), (xmax + 60, ymax + 60), size=(count, 2)):
        size = rng.uniform(0.3, 1.5)
        clear = network.clearance(np.array([[x, y]]), max_distance=POINT_CHECK_REACH)[0] > 1.0
        if clear and grid.try_place(disk_samples(x, y, size)):
            vertices, faces = blob_local(
                (size, size * rng.uniform(0.6, 1.0), size * 0.6), rng, 0.35, 1
            )
            z = float(ground.height(np.array([[x, y]]))[0])
            builder.add(vertices + (x, y, z), faces, Material.ROCK)


def place_clutter(
    rng: np.random.Generator,
    network: RoadNetwork,
    ground: Ground,
    grid: OccupancyGrid,
    kerb_grid: OccupancyGrid,
    lots: list[Lot],
    style: StreetStyle,
    builder: MeshBuilder,
) -> None:
    _lot_boundaries(builder, rng, ground, grid, lots, style)
    _side_objects(builder, rng, network, ground, kerb_grid, style)
    _junction_lights(builder, rng, network, ground, kerb_grid)
    _road_barriers(builder, rng, network, ground, grid, style)
    if style.rock_density > 0:
        _rocks(builder, rng, network, ground, grid, style.rock_density)
