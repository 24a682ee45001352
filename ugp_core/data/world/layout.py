"""Occupancy grid for placing objects without overlaps (roads, buildings, trees, cars).

Placement asks whether a footprint's sample points fall on free cells, then marks them; the grid
is coarse (0.5 m) because only plausibility matters, not exact contact.
"""

from __future__ import annotations

import numpy as np

from ugp_core.data.world.mesh import yaw_matrix
from ugp_core.data.world.roads import RoadNetwork

GRID_RESOLUTION = 0.5


class OccupancyGrid:
    def __init__(
        self, bounds: tuple[float, float, float, float], resolution: float = GRID_RESOLUTION
    ) -> None:
        xmin, ymin, xmax, ymax = bounds
        self.origin = np.array([xmin, ymin])
        self.resolution = resolution
        self.shape = (
            int(np.ceil((xmax - xmin) / resolution)) + 1,
            int(np.ceil((ymax - ymin) / resolution)) + 1,
        )
        self.occupied = np.zeros(self.shape, bool)

    def _cells(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cells = np.floor((np.asarray(points).reshape(-1, 2) - self.origin) / self.resolution)
        cells = cells.astype(np.int64)
        inside = (
            (cells >= 0).all(axis=1) & (cells[:, 0] < self.shape[0]) & (cells[:, 1] < self.shape[1])
        )
        return cells[:, 0], cells[:, 1], inside

    def is_free(self, points: np.ndarray) -> bool:
        """True when every (N, 2) point is inside the grid and on a free cell."""
        i, j, inside = self._cells(points)
        return bool(inside.all() and not self.occupied[i, j].any())

    def mark(self, points: np.ndarray) -> None:
        i, j, inside = self._cells(points)
        self.occupied[i[inside], j[inside]] = True

    def try_place(self, points: np.ndarray) -> bool:
        """Mark the (N, 2) footprint samples and return True if all were free."""
        if not self.is_free(points):
            return False
        self.mark(points)
        return True

    def mark_road_corridors(
        self, network: RoadNetwork, margin: float, lanes_only: bool = False
    ) -> None:
        """Occupy every cell within corridor half width + margin of each road centreline
        (lanes_only: only the driving lanes, leaving parking lanes and sidewalks free)."""
        for road in network.roads:
            extent = (
                road.half_width - road.parking_width if lanes_only else road.corridor_half_width
            )
            radius = extent + margin
            steps = np.arange(-radius, radius + self.resolution, self.resolution)
            offsets = np.stack(np.meshgrid(steps, steps), axis=-1).reshape(-1, 2)
            offsets = offsets[np.linalg.norm(offsets, axis=1) <= radius]
            self.mark((road.centerline[:, None, :] + offsets[None]).reshape(-1, 2))


def rectangle_samples(
    cx: float, cy: float, length: float, width: float, yaw: float, spacing: float = GRID_RESOLUTION
) -> np.ndarray:
    """(N, 2) float64 points covering a yawed rectangle centred on (cx, cy), edges included."""
    us = np.linspace(-length / 2, length / 2, max(int(np.ceil(length / spacing)) + 1, 2))
    vs = np.linspace(-width / 2, width / 2, max(int(np.ceil(width / spacing)) + 1, 2))
    local = np.stack(np.meshgrid(us, vs), axis=-1).reshape(-1, 2)
    return local @ yaw_matrix(yaw).T + (cx, cy)


def disk_samples(
    cx: float, cy: float, radius: float, spacing: float = GRID_RESOLUTION
) -> np.ndarray:
    """(N, 2) float64 points covering a disk (at least its centre)."""
    steps = np.arange(-radius, radius + 1e-9, spacing)
    local = np.stack(np.meshgrid(steps, steps), axis=-1).reshape(-1, 2)
    local = local[np.linalg.norm(local, axis=1) <= radius]
    return np.vstack([[0.0, 0.0], local]) + (cx, cy)
