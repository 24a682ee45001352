"""Mesh primitives, each returned as (vertices (V, 3) float64, triangles (T, 3) int64).

Local frames are z up with the object standing on z = z0. Winding is not consistent: Embree (via
Open3D's RaycastingScene) reports hits on both faces, and nothing here needs normals.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ugp_core.data.world.mesh import place_local

# Corners of the unit box [-0.5, 0.5]^2 x [0, 1]: bottom ring then top ring.
_UNIT_BOX = np.array(
    [
        [-0.5, -0.5, 0.0],
        [0.5, -0.5, 0.0],
        [0.5, 0.5, 0.0],
        [-0.5, 0.5, 0.0],
        [-0.5, -0.5, 1.0],
        [0.5, -0.5, 1.0],
        [0.5, 0.5, 1.0],
        [-0.5, 0.5, 1.0],
    ]
)
_BOX_FACES = np.array(
    [
        [0, 1, 2],
        [0, 2, 3],
        [4, 6, 5],
        [4, 7, 6],  # bottom, top
        [0, 4, 5],
        [0, 5, 1],
        [1, 5, 6],
        [1, 6, 2],
        [2, 6, 7],
        [2, 7, 3],
        [3, 7, 4],
        [3, 4, 0],
    ]
)


def box_local(
    length: float, width: float, height: float, cx: float = 0.0, cy: float = 0.0, z0: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box, `length` along x and `width` along y, centred on (cx, cy),
    z0..z0+height."""
    vertices = _UNIT_BOX * (length, width, height) + (cx, cy, z0)
    return vertices, _BOX_FACES.copy()


def box(
    x: float, y: float, z0: float, length: float, width: float, height: float, yaw: float
) -> tuple[np.ndarray, np.ndarray]:
    """Box standing at world (x, y, z0), rotated by yaw (radians) about z."""
    vertices, triangles = box_local(length, width, height)
    return place_local(vertices, x, y, z0, yaw), triangles


@lru_cache(maxsize=8)
def _frustum_template(segments: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit ring (segments, 2) and the faces of a frustum with a top cap."""
    angles = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    ring = np.column_stack([np.cos(angles), np.sin(angles)])
    i = np.arange(segments)
    j = (i + 1) % segments
    faces = np.concatenate(
        [
            np.column_stack([i, j, j + segments]),
            np.column_stack([i, j + segments, i + segments]),
            np.column_stack([np.full(segments, 2 * segments), i + segments, j + segments]),
        ]
    )
    ring.flags.writeable = False
    faces.flags.writeable = False
    return ring, faces


def frustum_local(
    radius_bottom: float, radius_top: float, z0: float, z1: float, segments: int = 8
) -> tuple[np.ndarray, np.ndarray]:
    """Truncated cone (a cylinder when the radii are equal) with a top cap."""
    ring, faces = _frustum_template(segments)
    vertices = np.empty((2 * segments + 1, 3))
    vertices[:segments, :2] = ring * radius_bottom
    vertices[:segments, 2] = z0
    vertices[segments : 2 * segments, :2] = ring * radius_top
    vertices[segments : 2 * segments, 2] = z1
    vertices[-1] = (0.0, 0.0, z1)
    return vertices, faces.copy()


@lru_cache(maxsize=4)
def icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit sphere: (V, 3) float64 vertices and (T, 3) int64 faces; 2 subdivisions -> 320 faces."""
    t = (1.0 + 5.0**0.5) / 2.0
    vertices = [
        [-1, t, 0],
        [1, t, 0],
        [-1, -t, 0],
        [1, -t, 0],
        [0, -1, t],
        [0, 1, t],
        [0, -1, -t],
        [0, 1, -t],
        [t, 0, -1],
        [t, 0, 1],
        [-t, 0, -1],
        [-t, 0, 1],
    ]
    faces = [
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ]

    def middle(a: int, b: int, midpoint: dict[tuple[int, int], int]) -> int:
        """Index of the vertex halfway along edge (a, b), appended once per subdivision."""
        key = (min(a, b), max(a, b))
        if key not in midpoint:
            midpoint[key] = len(vertices)
            vertices.append([(vertices[a][k] + vertices[b][k]) / 2.0 for k in range(3)])
        return midpoint[key]

    for _ in range(subdivisions):
        midpoint: dict[tuple[int, int], int] = {}
        refined = []
        for a, b, c in faces:
            ab, bc, ca = middle(a, b, midpoint), middle(b, c, midpoint), middle(c, a, midpoint)
            refined += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        faces = refined
    vertex_array = np.asarray(vertices, np.float64)
    vertex_array /= np.linalg.norm(vertex_array, axis=1, keepdims=True)
    vertex_array.flags.writeable = False
    face_array = np.asarray(faces, np.int64)
    face_array.flags.writeable = False
    return vertex_array, face_array


def blob_local(
    radii: tuple[float, float, float],
    rng: np.random.Generator,
    roughness: float,
    subdivisions: int = 2,
    num_lobes: int = 5,
) -> tuple[np.ndarray, np.ndarray]:
    """Irregular closed blob (tree crown, bush, rock) centred on the origin.

    The radius is modulated by a few random low-frequency lobes, so no two crowns share a shape;
    `roughness` (0..1) is the relative amplitude of the modulation.
    """
    unit, faces = icosphere(subdivisions)
    directions = rng.normal(size=(num_lobes, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    frequencies = rng.uniform(1.0, 3.0, num_lobes)
    phases = rng.uniform(0.0, 2.0 * np.pi, num_lobes)
    modulation = np.cos(frequencies * (unit @ directions.T) * np.pi + phases).mean(axis=1)
    scale = 1.0 + roughness * modulation * 1.5
    vertices = unit * scale[:, None] * np.asarray(radii)
    return vertices, faces.copy()


def _ridge_roof(
    half_length: float, half_width: float, z_eave: float, z_ridge: float, ridge_half: float
) -> tuple[np.ndarray, np.ndarray]:
    """Eave rectangle (+-half_length, +-half_width) at z_eave, ridge along x over +-ridge_half at
    z_ridge: two long slopes and two end faces (vertical gables when ridge_half == half_length,
    sloped hips when shorter)."""
    hx, hy = half_length, half_width
    vertices = np.array(
        [
            [-hx, -hy, z_eave],
            [hx, -hy, z_eave],
            [hx, hy, z_eave],
            [-hx, hy, z_eave],
            [-ridge_half, 0.0, z_ridge],
            [ridge_half, 0.0, z_ridge],
        ]
    )
    triangles = np.array([[0, 1, 5], [0, 5, 4], [3, 2, 5], [3, 5, 4], [0, 4, 3], [1, 5, 2]])
    return vertices, triangles


def gable_roof_local(
    length: float, width: float, z_eave: float, ridge_height: float, overhang: float = 0.3
) -> tuple[np.ndarray, np.ndarray]:
    """Two sloped planes with the ridge along x, plus the two gable triangles."""
    hx, hy = length / 2.0 + overhang, width / 2.0 + overhang
    return _ridge_roof(hx, hy, z_eave, z_eave + ridge_height, hx)


def hip_roof_local(
    length: float, width: float, z_eave: float, ridge_height: float, overhang: float = 0.3
) -> tuple[np.ndarray, np.ndarray]:
    """Four sloped planes; the ridge is shortened by the width so all slopes are equal."""
    hx, hy = length / 2.0 + overhang, width / 2.0 + overhang
    return _ridge_roof(hx, hy, z_eave, z_eave + ridge_height, max(hx - hy, 0.0))


def polyline_frames(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangents and left normals, both (K, 2), of a (K, 2) polyline (central differences)."""
    tangents = np.gradient(points, axis=0)
    tangents /= np.maximum(np.linalg.norm(tangents, axis=1, keepdims=True), 1e-9)
    normals = np.c_[-tangents[:, 1], tangents[:, 0]]
    return tangents, normals


def extrude_profile(
    points: np.ndarray, base_z: np.ndarray, profile: np.ndarray, closed: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Sweep a cross-section along a polyline (road surface, kerb, barrier, wall, hedge).

    points: (K, 2) centreline; base_z: (K,) height of the centreline; profile: (P, 2) float
    of (lateral offset to the left, height above base_z). Consecutive profile vertices are joined
    into strips; `closed` also joins the last profile vertex to the first (solid cross-sections).
    """
    _, normals = polyline_frames(points)
    num_k, num_p = len(points), len(profile)
    xy = points[:, None, :] + normals[:, None, :] * profile[None, :, 0, None]
    z = base_z[:, None] + profile[None, :, 1]
    vertices = np.concatenate([xy, z[..., None]], axis=2).reshape(-1, 3)
    segments = [(p, p + 1) for p in range(num_p - 1)]
    if closed:
        segments.append((num_p - 1, 0))
    k = np.arange(num_k - 1)[:, None]
    triangles = []
    for a, b in segments:
        v00, v01 = k * num_p + a, k * num_p + b
        v10, v11 = v00 + num_p, v01 + num_p
        triangles.append(np.concatenate([np.c_[v00, v01, v11], np.c_[v00, v11, v10]]))
    return vertices, np.concatenate(triangles)
