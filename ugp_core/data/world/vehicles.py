"""Cars, vans, trucks and buses: parked along kerbs and in driveways, or driving along lanes.

Moving vehicles are not part of the static mesh: the ray caster places them at each frame's
time, so the same car is seen at different places from frame to frame, as in a real drive.
Dimension ranges in vehicle_mesh are real-world sizes in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ugp_core.data.world.buildings import Lot
from ugp_core.data.world.layout import OccupancyGrid, rectangle_samples
from ugp_core.data.world.materials import Material
from ugp_core.data.world.mesh import MeshBuilder, TriangleMesh, place_local
from ugp_core.data.world.primitives import box_local, frustum_local
from ugp_core.data.world.roads import POINT_CHECK_REACH, ROAD_SAMPLE_SPACING, RoadNetwork
from ugp_core.data.world.styles import StreetStyle
from ugp_core.data.world.terrain import Ground

WHEEL_RADIUS = 0.33
BODY_CLEARANCE = 0.28  # underbody gap: wheels are visible below the body
PARKING_GAP = (0.6, 2.5)
PARKING_START = (0.0, 6.0)  # first slot's distance from a road's start
DRIVEWAY_GAP = 0.8  # between a driveway car's nose and the building front
KIND_WEIGHTS = {
    "sedan": 0.45,
    "hatchback": 0.2,
    "suv": 0.2,
    "van": 0.09,
    "truck": 0.04,
    "bus": 0.02,
}
MOVING_SPEED = {
    "urban": (6.0, 13.0),
    "suburban": (7.0, 14.0),
    "rural": (10.0, 20.0),
    "highway": (20.0, 32.0),
    "boulevard": (10.0, 17.0),
}
MOVING_SPEED_DEFAULT = (7.0, 14.0)


def _wheel(x: float, y: float, radius: float, width: float) -> tuple[np.ndarray, np.ndarray]:
    vertices, faces = frustum_local(radius, radius, -width / 2, width / 2, segments=8)
    vertices = vertices[:, [0, 2, 1]]  # axis along y
    return vertices + (x, y, radius), faces


def vehicle_mesh(rng: np.random.Generator, kind: str) -> tuple[TriangleMesh, float, float]:
    """Local mesh (x forward, y left, standing on z = 0) and its (length, width)."""
    builder = MeshBuilder()
    if kind in ("sedan", "hatchback", "suv"):
        length = {"sedan": (4.3, 4.9), "hatchback": (3.7, 4.3), "suv": (4.4, 5.0)}[kind]
        length = rng.uniform(*length)
        width = rng.uniform(1.72, 1.95)
        body_top = rng.uniform(0.95, 1.05) + (0.15 if kind == "suv" else 0.0)
        cabin_height = rng.uniform(0.42, 0.55)
        cabin_length = length * rng.uniform(0.45, 0.6 if kind != "sedan" else 0.5)
        cabin_x = -length * (0.05 if kind == "sedan" else 0.12)
        builder.add(
            *box_local(length, width, body_top - BODY_CLEARANCE, z0=BODY_CLEARANCE),
            Material.CAR_PAINT,
        )
        builder.add(
            *box_local(cabin_length, width * 0.86, cabin_height, cx=cabin_x, z0=body_top),
            Material.CAR_GLASS,
        )
        builder.add(
            *box_local(
                cabin_length * 0.85, width * 0.84, 0.05, cx=cabin_x, z0=body_top + cabin_height
            ),
            Material.CAR_PAINT,
        )
    else:
        length = {"van": (4.8, 6.0), "truck": (7.0, 10.0), "bus": (10.0, 12.5)}[kind]
        length = rng.uniform(*length)
        width = rng.uniform(2.0, 2.5)
        height = {"van": (2.0, 2.6), "truck": (2.8, 3.6), "bus": (2.9, 3.3)}[kind]
        height = rng.uniform(*height)
        if kind == "truck":
            cab = rng.uniform(1.8, 2.3)
            builder.add(
                *box_local(
                    cab,
                    width,
                    height * 0.8 - BODY_CLEARANCE,
                    cx=(length - cab) / 2,
                    z0=BODY_CLEARANCE + 0.2,
                ),
                Material.CAR_PAINT,
            )
            builder.add(
                *box_local(length - cab - 0.3, width, height - 0.5, cx=-cab / 2 - 0.15, z0=0.5),
                Material.METAL,
            )
        else:
            builder.add(
                *box_local(length, width, height - BODY_CLEARANCE, z0=BODY_CLEARANCE),
                Material.CAR_PAINT,
            )
            windows = box_local(length * 0.92, width + 0.02, height * 0.25, z0=height * 0.6)
            builder.add(*windows, Material.CAR_GLASS)
    axle = length / 2 - WHEEL_RADIUS - 0.5
    for x in (axle, -axle):
        for y in (width / 2 - 0.12, -(width / 2 - 0.12)):
            builder.add(*_wheel(x, y, WHEEL_RADIUS, 0.22), Material.METAL)
    return builder.build(), length, width


def random_kind(rng: np.random.Generator) -> str:
    kinds = list(KIND_WEIGHTS)
    weights = np.array([KIND_WEIGHTS[k] for k in kinds])
    return str(rng.choice(kinds, p=weights / weights.sum()))


@dataclass(frozen=True)
class MovingVehicle:
    """A vehicle driving along a lane at constant speed; pose at time t from its start station."""

    mesh: TriangleMesh  # local frame
    path: np.ndarray  # (K, 2) float64 lane polyline, ROAD_SAMPLE_SPACING apart
    heights: np.ndarray  # (K,) float64 road height along the path
    start: float  # station (m) along the path at t = 0
    velocity: float  # m/s, negative = driving against the path direction

    def pose_at(self, time: float) -> np.ndarray | None:
        """(4, 4) float64 local->world at `time` seconds, or None once off the lane's ends."""
        station = (self.start + self.velocity * time) / ROAD_SAMPLE_SPACING
        if not 0.0 <= station < len(self.path) - 2:
            return None
        k = int(station)
        w = station - k
        xy = self.path[k] * (1 - w) + self.path[k + 1] * w
        z = self.heights[k] * (1 - w) + self.heights[k + 1] * w
        direction = (self.path[k + 1] - self.path[k]) * np.sign(self.velocity)
        yaw = np.arctan2(direction[1], direction[0])
        transform = np.eye(4)
        c, s = np.cos(yaw), np.sin(yaw)
        transform[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        transform[:3, 3] = (xy[0], xy[1], z)
        return transform


def _add_vehicle(
    builder: MeshBuilder, mesh: TriangleMesh, x: float, y: float, z: float, yaw: float
) -> None:
    builder.add_mesh(
        TriangleMesh(
            place_local(mesh.vertices, x, y, z, yaw).astype(np.float32),
            mesh.triangles,
            mesh.materials,
        )
    )


def place_parked_vehicles(
    rng: np.random.Generator,
    network: RoadNetwork,
    ground: Ground,
    kerb_grid: OccupancyGrid,
    grid: OccupancyGrid,
    lots: list[Lot],
    style: StreetStyle,
    builder: MeshBuilder,
) -> None:
    """Parallel-parked cars in parking lanes, cars in driveways in front of built lots."""
    for road_id, road in enumerate(network.roads):
        if road.parking_width <= 0 or style.parked_car_probability <= 0:
            continue
        tangents, normals = road.frames
        for side in (1.0, -1.0):
            s = rng.uniform(*PARKING_START)
            while s < road.length - 6.0:
                mesh, length, width = vehicle_mesh(rng, random_kind(rng))
                k = int((s + length / 2) / ROAD_SAMPLE_SPACING)
                centre = road.centerline[k] + normals[k] * side * (
                    road.half_width - road.parking_width / 2 + 0.1
                )
                heading = np.arctan2(tangents[k, 1], tangents[k, 0]) + (0.0 if side < 0 else np.pi)
                heading += rng.normal(0.0, 0.03)
                clear = (
                    network.clearance(
                        centre[None],
                        exclude=road_id,
                        sidewalks=False,
                        max_distance=POINT_CHECK_REACH,
                    )[0]
                    > 2.5
                )
                footprint = rectangle_samples(centre[0], centre[1], length, width, heading)
                if (
                    rng.random() < style.parked_car_probability
                    and clear
                    and kerb_grid.try_place(footprint)
                ):
                    z = float(ground.road_height(centre[None])[0])
                    _add_vehicle(builder, mesh, centre[0], centre[1], z, heading)
                s += length + rng.uniform(*PARKING_GAP)
    for lot in lots:
        if not lot.built or rng.random() >= style.parked_car_probability:
            continue
        mesh, length, width = vehicle_mesh(rng, random_kind(rng))
        u = rng.uniform(-0.35, 0.35) * lot.frontage
        c, s = np.cos(lot.yaw), np.sin(lot.yaw)
        back = length / 2 + DRIVEWAY_GAP
        centre = lot.origin + np.array([c * u + s * back, s * u - c * back])
        heading = lot.yaw + np.pi / 2 + rng.normal(0.0, 0.1)
        if grid.try_place(rectangle_samples(centre[0], centre[1], length, width, heading)):
            z = float(ground.height(centre[None])[0])
            _add_vehicle(builder, mesh, centre[0], centre[1], z, heading)


def spawn_moving_vehicles(
    rng: np.random.Generator,
    network: RoadNetwork,
    ground: Ground,
    style: StreetStyle,
    style_name: str,
    ego_lane: int,
) -> list[MovingVehicle]:
    """Vehicles in every lane except the ego lane of the route, Poisson-many per km of lane."""
    speeds = MOVING_SPEED.get(style_name, MOVING_SPEED_DEFAULT)
    vehicles = []
    for road_id, road in enumerate(network.roads):
        for lane in range(2 * road.lanes_per_direction):
            if road_id == 0 and lane == ego_lane:
                continue
            path = road.offset_path(road.lane_offset(lane))
            heights = ground.road_height(path)
            forward = lane < road.lanes_per_direction
            for _ in range(rng.poisson(style.moving_cars_per_km_lane * road.length / 1000.0)):
                mesh, _, _ = vehicle_mesh(rng, random_kind(rng))
                speed = rng.uniform(*speeds) * (1.0 if forward else -1.0)
                vehicles.append(
                    MovingVehicle(mesh, path, heights, rng.uniform(0.0, road.length), speed)
                )
    return vehicles
