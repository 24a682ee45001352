"""Buildings on irregular lots along every road: varied footprints, heights, roofs and facades.

A building is a few boxes (rectangle, L, T, U or stepped footprints) in a local frame whose u axis
runs along the road and whose v axis points away from it (v = 0 is the front line). Facades facing
the road get relief (pilasters, balconies with railings, cornices, shop canopies), flat roofs get
parapets and rooftop plant, houses get gable or hip roofs. Lots vary in frontage, gap and setback
and follow the curving road, so facades never form one long regular wall. Ranges drawn inside the
part functions are real-world sizes in metres (balconies 0.9-1.6 m deep, and so on).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ugp_core.data.world.layout import OccupancyGrid, rectangle_samples
from ugp_core.data.world.materials import Material
from ugp_core.data.world.mesh import MeshBuilder, place_local
from ugp_core.data.world.primitives import (
    box_local,
    frustum_local,
    gable_roof_local,
    hip_roof_local,
)
from ugp_core.data.world.roads import ROAD_SAMPLE_SPACING, RoadNetwork
from ugp_core.data.world.styles import BuildingStyle
from ugp_core.data.world.terrain import Ground

FLOOR_HEIGHT = 3.0
FOUNDATION_DEPTH = 1.0  # walls start below the lowest ground point, so nothing floats
ROW_GAP = (3.0, 9.0)  # between a front-row lot and the one behind it
PLACEMENT_MARGIN = 0.4  # free space kept around a footprint
GLASS_FACADE_PROBABILITY = 0.12
ROUND_TOWER_PROBABILITY = 0.05
LOT_START = (0.0, 10.0)  # first lot's distance from a road's start


@dataclass(frozen=True)
class Volume:
    """One box of a building: centre (cu, cv), extent (lu, lv) in the lot frame, height (m)."""

    cu: float
    cv: float
    lu: float
    lv: float
    height: float


@dataclass(frozen=True)
class Lot:
    """A plot along a road: origin is the front-line centre, yaw points u along the road."""

    origin: np.ndarray
    yaw: float
    frontage: float
    depth: float
    built: bool


def plan_volumes(
    rng: np.random.Generator, style: BuildingStyle, frontage: float, depth: float
) -> list[Volume]:
    """Footprint and heights of one building in its lot frame."""
    height = rng.uniform(*style.height)
    if rng.random() >= style.compound_probability:
        return [Volume(0.0, depth / 2, frontage, depth, height)]
    shape = rng.choice(["L", "T", "U", "stepped"])
    if shape == "stepped":
        parts = rng.integers(2, 4)
        widths = rng.dirichlet(np.full(parts, 3.0)) * frontage
        left = -frontage / 2
        volumes = []
        for width in widths:
            front = rng.uniform(0.0, 3.0)
            part_depth = depth * rng.uniform(0.6, 1.0)
            volumes.append(
                Volume(
                    left + width / 2,
                    front + part_depth / 2,
                    width,
                    part_depth,
                    height * rng.uniform(0.55, 1.25),
                )
            )
            left += width
        return volumes
    front_depth = depth * rng.uniform(0.4, 0.65)
    wing_depth = depth - front_depth
    wing_width = frontage * rng.uniform(0.25, 0.45)
    volumes = [Volume(0.0, front_depth / 2, frontage, front_depth, height)]
    wing_centres = {"L": [rng.choice([-1.0, 1.0])], "T": [0.0], "U": [-1.0, 1.0]}[shape]
    for side in wing_centres:
        cu = side * (frontage - wing_width) / 2
        volumes.append(
            Volume(
                cu,
                front_depth + wing_depth / 2 - 0.01,
                wing_width,
                wing_depth + 0.02,
                height * rng.uniform(0.5, 1.0),
            )
        )
    return volumes


class _LocalParts:
    """Building parts in the lot frame; placed into the world in one transform at the end."""

    def __init__(self) -> None:
        self.parts: list[tuple[np.ndarray, np.ndarray, int]] = []

    def box(
        self,
        cu: float,
        cv: float,
        lu: float,
        lv: float,
        z0: float,
        height: float,
        material: int,
        yaw: float = 0.0,
    ) -> None:
        vertices, triangles = box_local(lu, lv, height, z0=z0)
        self.parts.append((place_local(vertices, cu, cv, 0.0, yaw), triangles, material))

    def add(self, vertices: np.ndarray, triangles: np.ndarray, material: int) -> None:
        self.parts.append((vertices, triangles, material))

    def place(self, builder: MeshBuilder, origin: np.ndarray, yaw: float) -> None:
        for vertices, triangles, material in self.parts:
            builder.add(place_local(vertices, origin[0], origin[1], 0.0, yaw), triangles, material)


def _facade_relief(
    parts: _LocalParts, rng: np.random.Generator, volume: Volume, z0: float, top: float
) -> None:
    """Relief on the road-facing facade (v = cv - lv / 2, outward normal -v)."""
    front = volume.cv - volume.lv / 2
    floors = int((top - z0 - FOUNDATION_DEPTH) // FLOOR_HEIGHT)
    ground_level = z0 + FOUNDATION_DEPTH
    if rng.random() < 0.5:  # pilasters
        spacing = rng.uniform(3.0, 6.0)
        width, depth = rng.uniform(0.3, 0.6), rng.uniform(0.15, 0.4)
        for u in np.arange(-volume.lu / 2 + width / 2, volume.lu / 2, spacing):
            parts.box(volume.cu + u, front - depth / 2, width, depth, z0, top - z0, Material.FACADE)
    if floors >= 2 and rng.random() < 0.55:  # balconies in columns
        spacing = rng.uniform(3.0, 5.5)
        width, depth = rng.uniform(1.6, min(3.5, spacing - 0.4)), rng.uniform(0.9, 1.6)
        columns = np.arange(-volume.lu / 2 + spacing / 2, volume.lu / 2 - width / 2, spacing)
        taken = rng.random(len(columns)) < 0.7
        first_floor = int(rng.integers(1, 3))
        for u in columns[taken]:
            for floor in range(first_floor, floors):
                z = ground_level + floor * FLOOR_HEIGHT
                parts.box(volume.cu + u, front - depth / 2, width, depth, z, 0.2, Material.CONCRETE)
                parts.box(
                    volume.cu + u, front - depth + 0.05, width, 0.1, z + 0.2, 0.9, Material.METAL
                )
    if rng.random() < 0.5:  # cornice band
        parts.box(volume.cu, front - 0.2, volume.lu + 0.4, 0.4, top - 0.6, 0.6, Material.CONCRETE)
    if floors >= 2 and rng.random() < 0.35:  # shop canopy
        reach = rng.uniform(1.0, 2.2)
        parts.box(
            volume.cu,
            front - reach / 2,
            volume.lu * rng.uniform(0.4, 0.95),
            reach,
            ground_level + rng.uniform(2.6, 3.4),
            0.25,
            Material.METAL,
        )


def _flat_roof(parts: _LocalParts, rng: np.random.Generator, volume: Volume, top: float) -> None:
    if rng.random() < 0.65:  # parapet
        height, thick = rng.uniform(0.5, 1.2), 0.25
        for du, dv, lu, lv in [
            (0, -1, volume.lu, thick),
            (0, 1, volume.lu, thick),
            (-1, 0, thick, volume.lv),
            (1, 0, thick, volume.lv),
        ]:
            parts.box(
                volume.cu + du * (volume.lu - thick) / 2,
                volume.cv + dv * (volume.lv - thick) / 2,
                lu,
                lv,
                top,
                height,
                Material.CONCRETE,
            )
    for _ in range(int(rng.integers(0, 4))):  # rooftop plant, stair houses
        lu = rng.uniform(0.5, 1.0) * min(5.0, volume.lu * 0.5)
        lv = rng.uniform(0.5, 1.0) * min(4.0, volume.lv * 0.5)
        cu = volume.cu + rng.uniform(-1, 1) * (volume.lu - lu) / 2 * 0.8
        cv = volume.cv + rng.uniform(-1, 1) * (volume.lv - lv) / 2 * 0.8
        parts.box(cu, cv, lu, lv, top, rng.uniform(0.8, 3.0), Material.METAL)


def _pitched_roof(parts: _LocalParts, rng: np.random.Generator, volume: Volume, top: float) -> None:
    along_u = volume.lu >= volume.lv
    length, width = (volume.lu, volume.lv) if along_u else (volume.lv, volume.lu)
    ridge = width * rng.uniform(0.25, 0.5)
    roof = gable_roof_local if rng.random() < 0.6 else hip_roof_local
    vertices, triangles = roof(length, width, top, ridge, overhang=rng.uniform(0.2, 0.6))
    if not along_u:
        vertices = vertices[:, [1, 0, 2]]
    vertices[:, 0] += volume.cu
    vertices[:, 1] += volume.cv
    parts.add(vertices, triangles, Material.ROOF)
    if rng.random() < 0.3:  # chimney
        parts.box(
            volume.cu + rng.uniform(-0.3, 0.3) * volume.lu,
            volume.cv + rng.uniform(-0.2, 0.2) * volume.lv,
            0.6,
            0.6,
            top,
            ridge + 0.8,
            Material.CONCRETE,
        )


def building_parts(
    rng: np.random.Generator,
    style: BuildingStyle,
    volumes: list[Volume],
    z0: float,
    ground_top: float,
) -> _LocalParts:
    """All boxes of one building (walls from z0, heights above the highest ground point)."""
    parts = _LocalParts()
    pitched = rng.random() < style.pitched_roof_probability
    for volume in volumes:
        top = ground_top + volume.height
        if not pitched and volume.height > 15 and rng.random() < ROUND_TOWER_PROBABILITY:
            radius = min(volume.lu, volume.lv) / 2
            vertices, triangles = frustum_local(radius, radius, z0, top, segments=12)
            vertices[:, :2] += (volume.cu, volume.cv)
            parts.add(vertices, triangles, Material.FACADE)
            continue
        glass = volume.height > 15 and rng.random() < GLASS_FACADE_PROBABILITY
        parts.box(
            volume.cu,
            volume.cv,
            volume.lu,
            volume.lv,
            z0,
            top - z0,
            Material.GLASS if glass else Material.FACADE,
        )
        if (
            not glass
            and volume.cv - volume.lv / 2 < 3.5
            and rng.random() < style.relief_probability
        ):
            _facade_relief(parts, rng, volume, z0, top)
        if pitched:
            _pitched_roof(parts, rng, volume, top)
        else:
            _flat_roof(parts, rng, volume, top)
    return parts


def _footprint_samples(
    volumes: list[Volume], origin: np.ndarray, yaw: float, margin: float
) -> np.ndarray:
    local = np.concatenate(
        [rectangle_samples(v.cu, v.cv, v.lu + 2 * margin, v.lv + 2 * margin, 0.0) for v in volumes]
    )
    c, s = np.cos(yaw), np.sin(yaw)
    return local @ np.array([[c, s], [-s, c]]) + origin


def place_buildings(
    rng: np.random.Generator,
    network: RoadNetwork,
    ground: Ground,
    grid: OccupancyGrid,
    style: BuildingStyle,
    builder: MeshBuilder,
) -> list[Lot]:
    """Walk both sides of every road in rows of lots; build where the footprint is free."""
    lots: list[Lot] = []
    for road in network.roads:
        tangents, normals = road.frames
        for side in (1.0, -1.0):
            for row in range(style.rows):
                row_offset = row * (style.depth[1] + rng.uniform(*ROW_GAP))
                s = rng.uniform(*LOT_START)
                while s < road.length:
                    frontage, depth = rng.uniform(*style.frontage), rng.uniform(*style.depth)
                    k = min(int((s + frontage / 2) / ROAD_SAMPLE_SPACING), len(road.centerline) - 1)
                    heading = np.arctan2(tangents[k, 1], tangents[k, 0])
                    yaw = heading + (0.0 if side > 0 else np.pi)
                    yaw += np.deg2rad(rng.normal(0.0, style.yaw_jitter_deg))
                    offset = road.corridor_half_width + rng.uniform(*style.setback) + row_offset
                    origin = road.centerline[k] + normals[k] * side * offset
                    built = False
                    if rng.random() < style.lot_probability:
                        built = _try_build(
                            rng, style, ground, grid, builder, origin, yaw, frontage, depth
                        )
                    lots.append(Lot(origin, float(yaw), frontage, depth, built))
                    s += frontage + rng.uniform(*style.gap)
    return lots


def _try_build(
    rng: np.random.Generator,
    style: BuildingStyle,
    ground: Ground,
    grid: OccupancyGrid,
    builder: MeshBuilder,
    origin: np.ndarray,
    yaw: float,
    frontage: float,
    depth: float,
) -> bool:
    away = np.array([-np.sin(yaw), np.cos(yaw)])
    # A smaller or set-back building often fits where the planned one does not.
    for shrink, push in ((1.0, 0.0), (0.65, 0.0), (0.65, 2.5)):
        volumes = plan_volumes(rng, style, frontage * shrink, depth * shrink)
        samples = _footprint_samples(volumes, origin + away * push, yaw, PLACEMENT_MARGIN)
        if grid.try_place(samples):
            heights = ground.height(samples)
            parts = building_parts(
                rng, style, volumes, heights.min() - FOUNDATION_DEPTH, heights.max()
            )
            parts.place(builder, origin + away * push, yaw)
            return True
    return False
