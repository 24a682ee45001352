"""Bird's-eye-view (BEV) occupancy image and the point -> BEV pixel / patch index.

Shapes: `points (N, 3) float32` -> image `(H, W) float32` with H = W = config.image_size, pixel
index `(N, 2) int64` as (u, v): u from x (image column), v from y (image row), so a point lands in
image[v, u] (and in CNN feature map [:, v >> beta, u >> beta] after beta 2x2 max-poolings).

Grid choice (deviation from the paper, which stretches 512 x 512 over each cloud's own x/y extent):
a FIXED metric resolution (config.resolution m/pixel) on a square grid centred on the cloud's x/y
bounding-box centre. With a per-cloud extent, one far outlier rescales every pixel and two scans of
the same place with different ranges get different pixel sizes, so the CNN sees a different scale
for the same structure; a fixed resolution gives the same scene the same pixels whatever the
cloud's extent (up to a shift of the centre). Points outside the grid (default 512 x 0.3 m =
153.6 m square) are not drawn; their pixel / patch index is clipped to the border.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BEVConfig:
    image_size: int = 512  # H = W pixels
    resolution: float = 0.3  # metres per pixel (fixed metric scale: same scene -> same pixels)
    num_poolings: int = 3  # beta: 2D max-poolings in the BEV CNN; patch = pixel >> beta

    def __post_init__(self) -> None:
        if self.image_size < 1:
            raise ValueError(f"image_size must be >= 1, got {self.image_size}")
        if not self.resolution > 0:
            raise ValueError(f"resolution must be > 0, got {self.resolution}")
        if self.num_poolings < 0:
            raise ValueError(f"num_poolings must be >= 0, got {self.num_poolings}")


@dataclass(frozen=True)
class BEVGrid:
    origin: np.ndarray  # (2,) float64: x, y (m) of the outer corner of pixel (u=0, v=0)
    resolution: float  # metres per pixel
    size: int  # pixels per side (H = W)


def bev_grid(points: np.ndarray, config: BEVConfig) -> BEVGrid:
    """Square grid of config.image_size pixels of config.resolution m, centred on the x/y
    bounding-box centre of points (N, 3) float (centred on (0, 0) for an empty cloud)."""
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {points.shape}")
    if len(points) == 0:
        centre = np.zeros(2)
    else:
        # Per-column reductions: axis-0 reductions of an (N, 3) array are ~5x slower in numpy.
        centre = np.array(
            [(float(points[:, a].min()) + float(points[:, a].max())) / 2.0 for a in range(2)]
        )
    half_extent = config.image_size * config.resolution / 2.0
    return BEVGrid(
        origin=centre - half_extent, resolution=float(config.resolution), size=config.image_size
    )


def _unclipped_pixels(points: np.ndarray, grid: BEVGrid) -> np.ndarray:
    """(N, 2) int64 pixel (u, v) of points (N, 3), not clipped to the grid."""
    xy = np.asarray(points)[:, :2].astype(np.float64)
    return np.floor((xy - grid.origin) / grid.resolution).astype(np.int64)


def bev_pixel_index(points: np.ndarray, grid: BEVGrid) -> np.ndarray:
    """Pixel (u from x, v from y) of each point: (N, 3) float -> (N, 2) int64 in [0, size-1]
    (points outside the grid are clipped to the nearest border pixel)."""
    return np.clip(_unclipped_pixels(points, grid), 0, grid.size - 1)


def rasterize_bev(points: np.ndarray, grid: BEVGrid) -> np.ndarray:
    """Binary occupancy image (size, size) float32 of points (N, 3): image[v, u] = 1 where at
    least one point falls; points outside the grid are not drawn."""
    image = np.zeros((grid.size, grid.size), dtype=np.float32)
    pixels = _unclipped_pixels(points, grid)
    inside = np.all((pixels >= 0) & (pixels < grid.size), axis=1)
    u, v = pixels[inside, 0], pixels[inside, 1]
    image.reshape(-1)[v * grid.size + u] = 1.0
    return image


def bev_patch_index(points: np.ndarray, grid: BEVGrid, num_poolings: int) -> np.ndarray:
    """BEV-CNN feature-map cell (u >> beta, v >> beta) of each point: (N, 3) -> (N, 2) int64 in
    [0, ceil(size / 2**beta) - 1] (beta = num_poolings, pixel index clipped first)."""
    return bev_pixel_index(points, grid) >> num_poolings
