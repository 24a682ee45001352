"""Triangle meshes with a material per triangle, and a builder that merges many small parts.

World generation creates thousands of small parts (boxes, cylinders, crowns); concatenating
numpy arrays once at the end is far cheaper than growing one mesh part by part.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TriangleMesh:
    """vertices: (V, 3) float32; triangles: (T, 3) int32 into vertices; materials: (T,) uint8."""

    vertices: np.ndarray
    triangles: np.ndarray
    materials: np.ndarray

    @property
    def num_triangles(self) -> int:
        return int(self.triangles.shape[0])

    def transformed(self, transform: np.ndarray) -> TriangleMesh:
        """Apply a (4, 4) rigid transform to the vertices."""
        rotation = transform[:3, :3]
        vertices = self.vertices.astype(np.float64) @ rotation.T + transform[:3, 3]
        return TriangleMesh(vertices.astype(np.float32), self.triangles, self.materials)

    @staticmethod
    def empty() -> TriangleMesh:
        return TriangleMesh(
            np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32), np.zeros((0,), np.uint8)
        )

    @staticmethod
    def concatenate(meshes: list[TriangleMesh]) -> TriangleMesh:
        meshes = [m for m in meshes if m.num_triangles]
        if not meshes:
            return TriangleMesh.empty()
        offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
        return TriangleMesh(
            np.concatenate([m.vertices for m in meshes]).astype(np.float32),
            np.concatenate([m.triangles + o for m, o in zip(meshes, offsets, strict=True)]).astype(
                np.int32
            ),
            np.concatenate([m.materials for m in meshes]).astype(np.uint8),
        )


class MeshBuilder:
    """Collects parts given as (vertices (V,3), triangles (T,3)) plus a material per part."""

    def __init__(self) -> None:
        self._parts: list[TriangleMesh] = []

    def add(self, vertices: np.ndarray, triangles: np.ndarray, material: int | np.ndarray) -> None:
        triangles = np.asarray(triangles, np.int32).reshape(-1, 3)
        materials = np.broadcast_to(np.asarray(material, np.uint8), (len(triangles),)).copy()
        self._parts.append(
            TriangleMesh(np.asarray(vertices, np.float32).reshape(-1, 3), triangles, materials)
        )

    def add_mesh(self, mesh: TriangleMesh) -> None:
        self._parts.append(mesh)

    def extend(self, other: MeshBuilder) -> None:
        self._parts.extend(other._parts)

    def build(self) -> TriangleMesh:
        return TriangleMesh.concatenate(self._parts)


def yaw_matrix(yaw: float) -> np.ndarray:
    """(2, 2) float64 rotation of the xy plane by yaw radians."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def place_local(vertices: np.ndarray, x: float, y: float, z: float, yaw: float) -> np.ndarray:
    """Move (V, 3) vertices from an object's local frame (z up) to the world: yaw, then shift."""
    out = np.array(vertices, np.float64, copy=True)
    out[:, :2] = out[:, :2] @ yaw_matrix(yaw).T + (x, y)
    out[:, 2] += z
    return out
