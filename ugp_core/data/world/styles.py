"""World styles: what makes a town urban, suburban, highway, rural or a boulevard.

A style fixes distributions (ranges, probabilities, spacings); the world seed draws from them, so
two worlds of one style share a character but no layout. Ranges are (low, high) in metres unless
named otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

Range = tuple[float, float]


@dataclass(frozen=True)
class RoadStyle:
    lanes_per_direction: int = 1
    lane_width: float = 3.3
    parking_width: float = 2.2  # parking lane (urban) or hard shoulder (highway); 0 = none
    median_width: float = 0.0  # > 0: divided road with a concrete barrier
    sidewalk_width: Range = (2.0, 3.5)  # 0 = no sidewalk and no kerb
    kerb_height: float = 0.14
    junction_spacing: Range = (60.0, 160.0)  # along the route; (inf, inf) = no junctions
    turn_probability: float = 0.35  # the route turns at a junction
    turn_radius: Range = (11.0, 20.0)
    curve_probability: float = 0.35  # a long bend between junctions
    curve_radius: Range = (40.0, 200.0)
    drift_curvature_std: float = 1.0 / 400.0  # 1/m, gentle wandering of "straight" stretches
    branch_length: Range = (50.0, 160.0)
    crossroad_probability: float = 0.6  # junction has arms on both sides
    ditch_depth: float = 0.0


@dataclass(frozen=True)
class TerrainStyle:
    base_amplitude: float = 1.5  # smooth relief the roads follow
    base_wavelength: Range = (250.0, 700.0)
    detail_amplitude: float = 0.6  # hills, banks and dips off the road
    detail_wavelength: Range = (12.0, 70.0)
    blend_distance: float = 8.0  # from the corridor edge to natural terrain
    grid_spacing: float = 2.0
    margin: float = 110.0  # terrain beyond the road network's bounding box


@dataclass(frozen=True)
class BuildingStyle:
    lot_probability: float = 0.85  # a lot gets a building
    rows: int = 2  # rows of lots behind each other along a road
    frontage: Range = (10.0, 32.0)
    depth: Range = (10.0, 22.0)
    gap: Range = (0.0, 6.0)
    setback: Range = (0.8, 4.0)
    height: Range = (9.0, 30.0)
    pitched_roof_probability: float = 0.1
    relief_probability: float = 0.7  # facade gets pilasters / balconies / cornices
    yaw_jitter_deg: float = 4.0
    compound_probability: float = 0.6  # L / T / U / stepped footprints instead of a rectangle


@dataclass(frozen=True)
class VegetationStyle:
    street_tree_spacing: Range = (9.0, 22.0)  # (inf, inf) = no street trees
    street_tree_probability: float = 0.6  # a road side has a tree row
    scattered_tree_density: float = 0.4  # trees per 1000 m^2 off the road
    bush_density: float = 0.6  # bushes per 1000 m^2 off the road
    forest_patches_per_km: float = 0.0
    conifer_fraction: float = 0.2


@dataclass(frozen=True)
class StreetStyle:
    lamp_spacing: Range = (22.0, 38.0)
    sign_spacing: Range = (25.0, 70.0)
    furniture_density: float = 0.12  # bins, benches, bollards, boxes per metre of sidewalk
    fence_probability: float = 0.3  # a lot front gets a fence / wall / hedge
    field_fence_probability: float = 0.0
    guardrail_probability: float = 0.0  # a road side gets a guardrail
    noise_wall_probability: float = 0.0
    utility_pole_spacing: Range = (float("inf"), float("inf"))
    rock_density: float = 0.0  # rocks per 1000 m^2
    parked_car_probability: float = 0.55  # a parking slot is taken
    moving_cars_per_km_lane: float = 10.0


@dataclass(frozen=True)
class WorldStyle:
    name: str
    road: RoadStyle
    terrain: TerrainStyle
    buildings: BuildingStyle
    vegetation: VegetationStyle
    street: StreetStyle
    drive_speed: Range = (9.0, 14.0)  # m/s; at 10 Hz frames are ~1-1.4 m apart


INF = float("inf")

STYLES: dict[str, WorldStyle] = {
    "urban": WorldStyle(
        name="urban",
        road=RoadStyle(lanes_per_direction=1, parking_width=2.3, junction_spacing=(55.0, 130.0)),
        terrain=TerrainStyle(base_amplitude=1.5, detail_amplitude=0.4),
        buildings=BuildingStyle(),
        vegetation=VegetationStyle(scattered_tree_density=0.25, bush_density=0.4),
        street=StreetStyle(),
        drive_speed=(8.0, 13.0),
    ),
    "suburban": WorldStyle(
        name="suburban",
        road=RoadStyle(
            parking_width=2.1,
            sidewalk_width=(1.5, 2.5),
            junction_spacing=(70.0, 180.0),
            curve_probability=0.45,
            curve_radius=(35.0, 160.0),
        ),
        terrain=TerrainStyle(base_amplitude=2.5, detail_amplitude=0.9, blend_distance=10.0),
        buildings=BuildingStyle(
            lot_probability=0.8,
            rows=1,
            frontage=(12.0, 24.0),
            depth=(8.0, 14.0),
            gap=(4.0, 14.0),
            setback=(4.0, 11.0),
            height=(3.0, 7.0),
            pitched_roof_probability=0.8,
            relief_probability=0.3,
            yaw_jitter_deg=12.0,
            compound_probability=0.5,
        ),
        vegetation=VegetationStyle(
            street_tree_spacing=(10.0, 25.0),
            street_tree_probability=0.5,
            scattered_tree_density=1.2,
            bush_density=2.0,
            conifer_fraction=0.3,
        ),
        street=StreetStyle(
            lamp_spacing=(28.0, 50.0),
            furniture_density=0.03,
            fence_probability=0.7,
            parked_car_probability=0.3,
            moving_cars_per_km_lane=5.0,
        ),
        drive_speed=(9.0, 14.0),
    ),
    "rural": WorldStyle(
        name="rural",
        road=RoadStyle(
            lane_width=3.0,
            parking_width=0.0,
            sidewalk_width=(0.0, 0.0),
            kerb_height=0.0,
            junction_spacing=(150.0, 400.0),
            turn_probability=0.3,
            curve_probability=0.6,
            curve_radius=(30.0, 150.0),
            drift_curvature_std=1.0 / 250.0,
            crossroad_probability=0.3,
            ditch_depth=0.5,
        ),
        terrain=TerrainStyle(
            base_amplitude=4.0,
            base_wavelength=(300.0, 900.0),
            detail_amplitude=1.8,
            detail_wavelength=(15.0, 90.0),
            blend_distance=14.0,
        ),
        buildings=BuildingStyle(
            lot_probability=0.18,
            rows=1,
            frontage=(12.0, 30.0),
            depth=(9.0, 20.0),
            gap=(20.0, 80.0),
            setback=(6.0, 30.0),
            height=(3.5, 9.0),
            pitched_roof_probability=0.85,
            relief_probability=0.1,
            yaw_jitter_deg=25.0,
            compound_probability=0.5,
        ),
        vegetation=VegetationStyle(
            street_tree_spacing=(8.0, 30.0),
            street_tree_probability=0.35,
            scattered_tree_density=1.6,
            bush_density=2.5,
            forest_patches_per_km=5.0,
            conifer_fraction=0.4,
        ),
        street=StreetStyle(
            lamp_spacing=(INF, INF),
            sign_spacing=(60.0, 160.0),
            furniture_density=0.0,
            fence_probability=0.5,
            field_fence_probability=0.5,
            guardrail_probability=0.15,
            utility_pole_spacing=(35.0, 60.0),
            rock_density=0.4,
            parked_car_probability=0.0,
            moving_cars_per_km_lane=3.0,
        ),
        drive_speed=(10.0, 16.0),
    ),
    "highway": WorldStyle(
        name="highway",
        road=RoadStyle(
            lanes_per_direction=3,
            lane_width=3.6,
            parking_width=2.5,
            median_width=3.0,
            sidewalk_width=(0.0, 0.0),
            kerb_height=0.0,
            junction_spacing=(INF, INF),
            turn_probability=0.0,
            curve_probability=0.5,
            curve_radius=(350.0, 1200.0),
            drift_curvature_std=1.0 / 3000.0,
            ditch_depth=0.7,
        ),
        terrain=TerrainStyle(
            base_amplitude=3.0,
            base_wavelength=(500.0, 1200.0),
            detail_amplitude=2.5,
            detail_wavelength=(25.0, 120.0),
            blend_distance=12.0,
        ),
        buildings=BuildingStyle(
            lot_probability=0.12,
            rows=1,
            frontage=(25.0, 70.0),
            depth=(20.0, 50.0),
            gap=(30.0, 120.0),
            setback=(20.0, 60.0),
            height=(6.0, 14.0),
            pitched_roof_probability=0.1,
            relief_probability=0.1,
            yaw_jitter_deg=10.0,
        ),
        vegetation=VegetationStyle(
            street_tree_spacing=(INF, INF),
            scattered_tree_density=0.8,
            bush_density=1.5,
            forest_patches_per_km=3.0,
            conifer_fraction=0.5,
        ),
        street=StreetStyle(
            lamp_spacing=(45.0, 60.0),
            sign_spacing=(150.0, 400.0),
            furniture_density=0.0,
            fence_probability=0.0,
            field_fence_probability=0.3,
            guardrail_probability=0.8,
            noise_wall_probability=0.35,
            parked_car_probability=0.0,
            moving_cars_per_km_lane=14.0,
        ),
        drive_speed=(17.0, 20.0),
    ),
    # The corridor case: a long, nearly straight road between regular tree rows with open land
    # behind (a riverside or park drive, like MulRan Riverside). Translation along the road is
    # weakly constrained, so a model must tell one stretch of trees from the next.
    "boulevard": WorldStyle(
        name="boulevard",
        road=RoadStyle(
            lanes_per_direction=2,
            parking_width=0.0,
            median_width=0.0,
            sidewalk_width=(2.5, 4.5),
            junction_spacing=(250.0, 700.0),
            turn_probability=0.2,
            curve_probability=0.15,
            curve_radius=(300.0, 900.0),
            drift_curvature_std=1.0 / 2000.0,
            crossroad_probability=0.4,
        ),
        terrain=TerrainStyle(base_amplitude=1.0, detail_amplitude=0.5, blend_distance=10.0),
        buildings=BuildingStyle(
            lot_probability=0.15,
            rows=1,
            frontage=(15.0, 40.0),
            depth=(12.0, 25.0),
            gap=(25.0, 90.0),
            setback=(12.0, 40.0),
            height=(6.0, 30.0),
            relief_probability=0.3,
        ),
        vegetation=VegetationStyle(
            street_tree_spacing=(6.0, 12.0),
            street_tree_probability=0.95,
            scattered_tree_density=0.8,
            bush_density=1.5,
            conifer_fraction=0.15,
        ),
        street=StreetStyle(
            lamp_spacing=(28.0, 40.0),
            sign_spacing=(80.0, 200.0),
            furniture_density=0.01,
            fence_probability=0.2,
            guardrail_probability=0.3,
            parked_car_probability=0.0,
            moving_cars_per_km_lane=8.0,
        ),
        drive_speed=(11.0, 16.0),
    ),
}
