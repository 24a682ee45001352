"""Road network: a winding main route (the drive) with junctions, turns and side branches.

Roads are centrelines sampled every ROAD_SAMPLE_SPACING metres. Curvature is integrated along
the arc length with linear ramps between segments (clothoid-like transitions), so bends are smooth
and no two routes share a shape. At a junction the route may turn (leaving a straight arm behind)
and side arms branch off at irregular angles, giving T-junctions and crossroads.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from ugp_core.data.world.primitives import polyline_frames
from ugp_core.data.world.styles import RoadStyle

ROAD_SAMPLE_SPACING = 1.0
# Bounded KD queries are far faster; placement checks only care about nearby roads.
POINT_CHECK_REACH = 40.0
TURN_ANGLE_STD_DEG = 12.0  # junction turns are about, not exactly, 90 degrees
BRANCH_ANGLE_STD_DEG = 18.0
RAMP_LENGTH = (5.0, 15.0)  # curvature transition length for turns and for bends (m)


@dataclass(frozen=True)
class Road:
    """centerline: (K, 2) float64, samples ROAD_SAMPLE_SPACING apart; widths in metres."""

    centerline: np.ndarray
    lanes_per_direction: int
    lane_width: float
    parking_width: float
    median_width: float
    sidewalk_width: float
    kerb_height: float

    @property
    def half_width(self) -> float:
        """Centre to kerb (carriageway incl. parking lane or shoulder)."""
        return (
            self.median_width / 2 + self.lanes_per_direction * self.lane_width + self.parking_width
        )

    @property
    def corridor_half_width(self) -> float:
        """Centre to the outer edge of the sidewalk."""
        return self.half_width + self.sidewalk_width

    @property
    def length(self) -> float:
        return (len(self.centerline) - 1) * ROAD_SAMPLE_SPACING

    @cached_property
    def frames(self) -> tuple[np.ndarray, np.ndarray]:
        """Unit tangents and left normals, both (K, 2) float64."""
        return polyline_frames(self.centerline)

    def lane_offset(self, lane: int) -> float:
        """Signed lateral offset (left positive) of lane centre `lane`: 0..n-1 drive forward on
        the right (right-hand traffic, lane 0 nearest the kerb), n..2n-1 oncoming on the left."""
        n = self.lanes_per_direction
        inner = self.median_width / 2
        if lane < n:
            return -(inner + (n - 1 - lane + 0.5) * self.lane_width)
        return inner + (lane - n + 0.5) * self.lane_width

    def offset_path(self, offset: float) -> np.ndarray:
        """(K, 2) polyline parallel to the centreline at a signed lateral offset."""
        return self.centerline + self.frames[1] * offset


@dataclass
class RoadNetwork:
    """roads[0] is the main route that the sensor drives along."""

    roads: list[Road]
    junctions: list[np.ndarray] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._trees = [cKDTree(road.centerline) for road in self.roads]

    @property
    def route(self) -> Road:
        return self.roads[0]

    def bounds(self) -> tuple[float, float, float, float]:
        points = np.concatenate([road.centerline for road in self.roads])
        (xmin, ymin), (xmax, ymax) = points.min(axis=0), points.max(axis=0)
        return float(xmin), float(ymin), float(xmax), float(ymax)

    def centerline_distances(self, xy: np.ndarray, max_distance: float = np.inf) -> np.ndarray:
        """(N, R) float64: distance of each (N, 2) point to each road's centreline samples;
        inf where farther than max_distance (bounded queries are much faster)."""
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        return np.stack(
            [tree.query(xy, distance_upper_bound=max_distance)[0] for tree in self._trees], axis=1
        )

    def clearance(
        self,
        xy: np.ndarray,
        exclude: int | None = None,
        sidewalks: bool = True,
        max_distance: float = np.inf,
    ) -> np.ndarray:
        """(N,) float64: signed distance outside the nearest road corridor (negative = inside).

        sidewalks=False measures to the kerb line instead of the outer sidewalk edge; `exclude`
        leaves one road out (a road's own kerb must not be cut by itself). Points farther than
        max_distance from every centreline get inf.
        """
        distances = self.centerline_distances(xy, max_distance)
        widths = np.array(
            [road.corridor_half_width if sidewalks else road.half_width for road in self.roads]
        )
        clearance = distances - widths
        if exclude is not None:
            clearance[:, exclude] = np.inf
        return clearance.min(axis=1)

    def nearest_road(
        self, xy: np.ndarray, max_distance: float = np.inf
    ) -> tuple[np.ndarray, np.ndarray]:
        """(N,) int64 road index whose corridor edge is nearest, and (N,) float64 signed clearance
        (inf beyond max_distance from every centreline)."""
        distances = self.centerline_distances(xy, max_distance)
        clearance = distances - np.array([road.corridor_half_width for road in self.roads])
        index = clearance.argmin(axis=1)
        return index, clearance[np.arange(len(index)), index]


def _integrate(start: np.ndarray, heading: float, curvature: np.ndarray) -> np.ndarray:
    """(len(curvature) + 1, 2) points of a path with the given per-sample curvature (1/m)."""
    headings = heading + np.concatenate([[0.0], np.cumsum(curvature)]) * ROAD_SAMPLE_SPACING
    steps = np.c_[np.cos(headings[:-1]), np.sin(headings[:-1])] * ROAD_SAMPLE_SPACING
    return np.vstack([start, start + np.cumsum(steps, axis=0)])


def _ramp(start: float, end: float, length: float) -> np.ndarray:
    n = max(int(round(length / ROAD_SAMPLE_SPACING)), 1)
    return np.linspace(start, end, n + 1)[1:]


def _arc(curvature: float, angle: float, ramp: float) -> np.ndarray:
    """Curvature samples of a bend turning by `angle` (rad): ramp up, hold, ramp down."""
    up = _ramp(0.0, curvature, ramp)
    turned_by_ramps = abs(curvature) * len(up) * ROAD_SAMPLE_SPACING
    hold_length = max(abs(angle) - turned_by_ramps, 0.0) / max(abs(curvature), 1e-9)
    hold = np.full(int(round(hold_length / ROAD_SAMPLE_SPACING)), curvature)
    return np.concatenate([up, hold, up[::-1]])


def _drift(rng: np.random.Generator, length: float, std: float) -> np.ndarray:
    """Gently wandering stretch: curvature ramps to a random target and back."""
    target = float(np.clip(rng.normal(0.0, std), -4 * std, 4 * std))
    half = _ramp(0.0, target, length / 2)
    return np.concatenate([half, half[::-1]])


def route_curvature(
    rng: np.random.Generator, style: RoadStyle, length: float
) -> tuple[np.ndarray, list[tuple[int, float, float]]]:
    """Curvature samples of the main route and its junctions as (sample index, turn, radius)."""
    pieces: list[np.ndarray] = []
    junctions: list[tuple[int, float, float]] = []
    total = 0
    next_junction = np.inf
    if np.isfinite(style.junction_spacing[1]):
        next_junction = rng.uniform(*style.junction_spacing) * rng.uniform(0.3, 1.0)
    while total * ROAD_SAMPLE_SPACING < length:
        position = total * ROAD_SAMPLE_SPACING
        if position >= next_junction:
            turn, radius = 0.0, rng.uniform(*style.turn_radius)
            if rng.random() < style.turn_probability:
                sign = rng.choice([-1.0, 1.0])
                turn = sign * np.deg2rad(90.0 + rng.normal(0.0, TURN_ANGLE_STD_DEG))
                piece = _arc(sign / radius, turn, RAMP_LENGTH[0])
            else:
                piece = np.zeros(int(2 * radius / ROAD_SAMPLE_SPACING))
            junctions.append((total, turn, radius))
            next_junction = (
                position + len(piece) * ROAD_SAMPLE_SPACING + rng.uniform(*style.junction_spacing)
            )
        elif rng.random() < style.curve_probability:
            radius = rng.uniform(*style.curve_radius)
            angle = np.deg2rad(rng.uniform(15.0, 60.0))
            piece = _arc(rng.choice([-1.0, 1.0]) / radius, angle, RAMP_LENGTH[1])
        else:
            piece = _drift(rng, rng.uniform(20.0, 50.0), style.drift_curvature_std)
        pieces.append(piece)
        total += len(piece)
    return np.concatenate(pieces), junctions


def _road(
    centerline: np.ndarray, style: RoadStyle, sidewalk: float, lanes: int | None = None
) -> Road:
    return Road(
        centerline,
        lanes or style.lanes_per_direction,
        style.lane_width,
        style.parking_width,
        style.median_width,
        sidewalk,
        style.kerb_height,
    )


def _branch(
    rng: np.random.Generator, style: RoadStyle, start: np.ndarray, heading: float, sidewalk: float
) -> Road:
    length = rng.uniform(*style.branch_length)
    curvature = np.concatenate(
        [_drift(rng, length / 2, style.drift_curvature_std * 2) for _ in range(2)]
    )
    return _road(_integrate(start, heading, curvature), style, sidewalk, lanes=1)


def generate_road_network(
    rng: np.random.Generator, style: RoadStyle, route_length: float
) -> RoadNetwork:
    """Main route of at least `route_length` metres plus branch roads at its junctions."""
    sidewalk = rng.uniform(*style.sidewalk_width)
    heading = rng.uniform(0.0, 2.0 * np.pi)
    curvature, junction_specs = route_curvature(rng, style, route_length)
    route = _integrate(np.zeros(2), heading, curvature)
    headings = heading + np.concatenate([[0.0], np.cumsum(curvature)]) * ROAD_SAMPLE_SPACING
    roads = [_road(route, style, sidewalk)]
    junction_points = []
    for index, turn, radius in junction_specs:
        arrive = headings[index]
        start = route[index]
        # The junction centre: the turn arc's virtual corner, or mid-way through a straight one.
        corner = start + radius * np.array([np.cos(arrive), np.sin(arrive)])
        junction_points.append(corner)
        arms: list[tuple[np.ndarray, float]] = []
        if turn != 0.0:
            arms.append((start, arrive))  # straight on, from where the turn began
            if rng.random() < style.crossroad_probability:
                arms.append((corner, arrive - np.sign(turn) * np.pi / 2))
        else:
            sides = (
                [1.0, -1.0]
                if rng.random() < style.crossroad_probability
                else [rng.choice([1.0, -1.0])]
            )
            for side in sides:
                arms.append((corner, arrive + side * np.pi / 2))
        for arm_start, arm_heading in arms:
            jitter = (
                np.deg2rad(rng.normal(0.0, BRANCH_ANGLE_STD_DEG)) if arm_start is corner else 0.0
            )
            roads.append(_branch(rng, style, arm_start, arm_heading + jitter, sidewalk))
    return RoadNetwork(roads, junction_points)
