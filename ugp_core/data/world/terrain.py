"""Undulating ground: a smooth relief that roads follow, plus detail that fades in off the road.

Heights are sums of plane waves in random directions with a red spectrum (long waves carry most
of the amplitude), which looks like natural terrain and never repeats on the scale of a drive.
Near a road the ground is pulled to kerb level (yards sit at the sidewalk height) or dips into a
ditch (rural roads, highways) before blending to the natural relief.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ugp_core.data.world.roads import RoadNetwork
from ugp_core.data.world.styles import TerrainStyle

NUM_WAVES = 8
UNDER_ROAD_DEPTH = 0.25  # ground under road/sidewalk ribbons is hidden below them
EDGE_DROP = 0.03  # ground at the corridor edge sits just below the sidewalk / road
DITCH_OFFSET = 1.6  # ditch centre beyond the road edge (m)
DITCH_HALF_WIDTH = 1.0


@dataclass(frozen=True)
class WaveField:
    """Sum of K plane waves: amplitude * cos(wavenumber * direction . xy + phase)."""

    directions: np.ndarray  # (K, 2) float64 unit vectors
    wavenumbers: np.ndarray  # (K,) float64 rad/m
    phases: np.ndarray  # (K,) float64
    amplitudes: np.ndarray  # (K,) float64 m

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) -> (N,) float64 height."""
        arguments = (
            np.asarray(xy, np.float64) @ self.directions.T
        ) * self.wavenumbers + self.phases
        return np.cos(arguments) @ self.amplitudes


def random_wave_field(
    rng: np.random.Generator,
    wavelength: tuple[float, float],
    amplitude: float,
    num_waves: int = NUM_WAVES,
) -> WaveField:
    """Waves with wavelengths in the given range; RMS height ~= amplitude."""
    angles = rng.uniform(0.0, 2.0 * np.pi, num_waves)
    lengths = np.exp(rng.uniform(np.log(wavelength[0]), np.log(wavelength[1]), num_waves))
    weights = lengths / lengths.sum()
    # RMS of a sum of independent cosines is sqrt(sum a^2 / 2).
    amplitudes = weights * amplitude * np.sqrt(2.0) / np.sqrt((weights**2).sum())
    return WaveField(
        np.c_[np.cos(angles), np.sin(angles)],
        2.0 * np.pi / lengths,
        rng.uniform(0.0, 2.0 * np.pi, num_waves),
        amplitudes,
    )


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


@dataclass
class Ground:
    """The ground surface of a world: `road_height` under roads, `height` everywhere else."""

    base: WaveField
    detail: WaveField
    network: RoadNetwork
    style: TerrainStyle
    ditch_depth: float

    def road_height(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) -> (N,) float64 height of the road surface (the smooth relief)."""
        return self.base(xy)

    def height(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) -> (N,) float64 height of the terrain mesh (hidden under road corridors)."""
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        reach = max(r.corridor_half_width for r in self.network.roads) + self._blend_reach()
        road, clearance = self.network.nearest_road(xy, max_distance=reach)
        kerbs = np.array(
            [r.kerb_height if r.sidewalk_width > 0 else 0.0 for r in self.network.roads]
        )
        base = self.base(xy)
        edge_level = base + kerbs[road.clip(0, len(kerbs) - 1)] - EDGE_DROP
        blend = _smoothstep((clearance - self.style.grid_spacing) / self.style.blend_distance)
        height = edge_level + blend * (base + self.detail(xy) - edge_level)
        if self.ditch_depth > 0:
            profile = np.exp(-(((clearance - DITCH_OFFSET) / DITCH_HALF_WIDTH) ** 2))
            height -= self.ditch_depth * profile * _smoothstep(clearance / 0.8)
        return np.where(clearance < 0.0, base - UNDER_ROAD_DEPTH, height)

    def _blend_reach(self) -> float:
        return (
            self.style.grid_spacing
            + self.style.blend_distance
            + DITCH_OFFSET
            + 3 * DITCH_HALF_WIDTH
        )


def generate_ground(
    rng: np.random.Generator, network: RoadNetwork, style: TerrainStyle, ditch_depth: float
) -> Ground:
    base = random_wave_field(rng, style.base_wavelength, style.base_amplitude)
    detail = random_wave_field(rng, style.detail_wavelength, style.detail_amplitude)
    return Ground(base, detail, network, style, ditch_depth)


def terrain_mesh(ground: Ground) -> tuple[np.ndarray, np.ndarray]:
    """Height-field grid over the network's bounds plus margin: (V, 3) float64, (T, 3) int64."""
    xmin, ymin, xmax, ymax = ground.network.bounds()
    margin, spacing = ground.style.margin, ground.style.grid_spacing
    xs = np.arange(xmin - margin, xmax + margin + spacing, spacing)
    ys = np.arange(ymin - margin, ymax + margin + spacing, spacing)
    grid_x, grid_y = np.meshgrid(xs, ys, indexing="ij")
    xy = np.c_[grid_x.ravel(), grid_y.ravel()]
    vertices = np.c_[xy, ground.height(xy)]
    index = np.arange(len(xy)).reshape(len(xs), len(ys))
    a, b = index[:-1, :-1].ravel(), index[1:, :-1].ravel()
    c, d = index[:-1, 1:].ravel(), index[1:, 1:].ravel()
    triangles = np.concatenate([np.c_[a, b, d], np.c_[a, d, c]])
    return vertices, triangles
