"""LiDAR ray casting against a world with Open3D's RaycastingScene (Embree BVH).

The static mesh is put into one scene once; the moving vehicles near the sensor go into a small
scene built per frame, and each ray keeps the nearer of the two hits. Foliage is porous: a share
of the beams that hit a crown are cast on from the hit point, so crowns return scattered points
from inside and behind them. Then the sensor model applies range limits, dropout (base rate,
material, range, grazing incidence), Gaussian range noise and an intensity model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from ugp_core.data.sensors import SensorModel
from ugp_core.data.world import World
from ugp_core.data.world.materials import MATERIAL_DROPOUT, MATERIAL_POROSITY, MATERIAL_REFLECTIVITY
from ugp_core.data.world.mesh import TriangleMesh

VEHICLE_REACH = 15.0  # moving vehicles farther than max_range + this are not cast against
PORE_STEP = 0.05  # a beam through foliage continues this far past the hit (m)
GRAZING_DROPOUT = 0.5  # loss probability at grazing incidence, scaled by (1 - cos)^20
INTENSITY_NOISE = 0.02


@dataclass(frozen=True)
class Scan:
    """points: (N, 3) float32 in the sensor frame; intensity: (N,) float32 in [0, 1];
    ring: (N,) int16 beam index (0 = top beam)."""

    points: np.ndarray
    intensity: np.ndarray
    ring: np.ndarray

    def xyzi(self) -> np.ndarray:
        """(N, 4) float32 rows x, y, z, intensity (the KITTI .bin layout)."""
        return np.c_[self.points, self.intensity].astype(np.float32)


def _scene(mesh: TriangleMesh) -> o3d.t.geometry.RaycastingScene:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.ascontiguousarray(mesh.vertices, np.float32)),
        o3d.core.Tensor(np.ascontiguousarray(mesh.triangles, np.uint32)),
    )
    return scene


def ego_body_hits(directions: np.ndarray, sensor: SensorModel) -> np.ndarray:
    """(R,) bool: rays from the sensor origin along `directions` (R, 3) (sensor frame) that enter
    the ego body box (slab test; the box lies under the sensor, so any entry is in front of it)."""
    length, width, roof = sensor.ego_box
    low = np.array([-length / 2, -width / 2, -sensor.mount_height])
    high = np.array([length / 2, width / 2, roof - sensor.mount_height])
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = low / directions, high / directions
    t_near = np.nanmax(np.minimum(t1, t2), axis=1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=1)
    return (t_near <= t_far) & (t_far > 0)


class LidarSimulator:
    """Casts scans of one sensor model in one world; `scan` is deterministic given its rng."""

    def __init__(self, world: World, sensor: SensorModel) -> None:
        self.world = world
        self.sensor = sensor
        self._static = _scene(world.mesh)
        self._static_materials = world.mesh.materials
        self._beam_loss = sensor.beam_loss()

    def _vehicles_at(self, time: float, position: np.ndarray) -> TriangleMesh:
        reach = self.sensor.max_range + VEHICLE_REACH
        meshes = []
        for vehicle in self.world.moving_vehicles:
            pose = vehicle.pose_at(time)
            if pose is not None and np.linalg.norm(pose[:2, 3] - position[:2]) < reach:
                meshes.append(vehicle.mesh.transformed(pose))
        return TriangleMesh.concatenate(meshes)

    def _cast(
        self, origins: np.ndarray, directions: np.ndarray, dynamic: tuple | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(R,) range (inf = no hit), (R,) uint8 material, (R, 3) surface normal."""
        rays = o3d.core.Tensor(np.c_[origins, directions].astype(np.float32))
        hit = self._static.cast_rays(rays)
        t = hit["t_hit"].numpy().astype(np.float64)
        primitive = hit["primitive_ids"].numpy()
        normals = hit["primitive_normals"].numpy()
        found = np.isfinite(t)
        materials = np.zeros(len(t), np.uint8)
        materials[found] = self._static_materials[primitive[found]]
        if dynamic is not None:
            scene, dynamic_materials = dynamic
            hit = scene.cast_rays(rays)
            t_dynamic = hit["t_hit"].numpy().astype(np.float64)
            nearer = t_dynamic < t
            t[nearer] = t_dynamic[nearer]
            materials[nearer] = dynamic_materials[hit["primitive_ids"].numpy()[nearer]]
            normals[nearer] = hit["primitive_normals"].numpy()[nearer]
        return t, materials, normals

    def scan(self, pose: np.ndarray, time: float, rng: np.random.Generator) -> Scan:
        """Scan from lidar pose (4, 4) float64 (sensor -> world) at `time` seconds."""
        sensor = self.sensor
        directions, beams = sensor.ray_directions(rng.uniform(0.0, sensor.azimuth_resolution_deg))
        rotation, position = pose[:3, :3], pose[:3, 3]
        # einsum, not matmul: (N, 3) @ (3, 3) through multithreaded BLAS stalls on a busy machine.
        world_directions = np.einsum("ij,kj->ik", directions, rotation)
        origins = np.broadcast_to(position, world_directions.shape)
        vehicles = self._vehicles_at(time, position)
        dynamic = (_scene(vehicles), vehicles.materials) if vehicles.num_triangles else None

        ranges, materials, normals = self._cast(origins, world_directions, dynamic)
        hit = np.isfinite(ranges)
        through = np.flatnonzero(hit & (rng.random(len(ranges)) < MATERIAL_POROSITY[materials]))
        if len(through):
            start = ranges[through] + PORE_STEP
            beyond, beyond_materials, beyond_normals = self._cast(
                origins[through] + world_directions[through] * start[:, None],
                world_directions[through],
                dynamic,
            )
            ranges[through] = start + beyond
            materials[through] = beyond_materials
            normals[through] = beyond_normals

        cosine = np.abs(np.einsum("ij,ij->i", normals, world_directions))
        relative_range = ranges / sensor.max_range
        loss = (
            sensor.dropout
            + MATERIAL_DROPOUT[materials]
            + sensor.far_dropout * relative_range**2
            + sensor.falloff_loss(np.where(np.isfinite(ranges), ranges, 0.0))
            + GRAZING_DROPOUT * (1.0 - cosine) ** 20
            + self._beam_loss[beams]
        )
        keep = (
            np.isfinite(ranges)
            & (ranges >= sensor.min_range)
            & (ranges <= sensor.max_range)
            & (rng.random(len(ranges)) >= loss)
            & ~ego_body_hits(directions, sensor)
            & ~sensor.blocked(directions)
        )
        noise = np.clip(
            rng.normal(0.0, sensor.range_noise_std, int(keep.sum())),
            -3 * sensor.range_noise_std,
            3 * sensor.range_noise_std,
        )
        measured = ranges[keep] + noise
        if sensor.range_resolution > 0:
            measured = np.round(measured / sensor.range_resolution) * sensor.range_resolution
        points = directions[keep] * measured[:, None]
        intensity = (
            MATERIAL_REFLECTIVITY[materials[keep]]
            * (0.3 + 0.7 * cosine[keep])
            * (1.0 - 0.3 * relative_range[keep])
        )
        intensity = np.clip(intensity + rng.normal(0.0, INTENSITY_NOISE, len(intensity)), 0.0, 1.0)
        return Scan(points.astype(np.float32), intensity.astype(np.float32), beams[keep])
