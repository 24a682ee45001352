"""Bird's-eye pictures of a registration: the two clouds before and after, coloured by cloud.

Left panel: source (orange) and target (blue) as given. Right panel: the source moved by the
transform onto the target. Correspondences (optional) are drawn on the right panel from the moved
source point to its target point: green when closer than `inlier_radius`, red otherwise, so good
matches collapse to dots and wrong ones show as long red strokes.

matplotlib (Agg backend, no display) is imported on first use.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ugp_core.geometry import KDTree, apply_transform


@dataclass(frozen=True)
class ViewConfig:
    max_points_drawn: int = 40_000  # per cloud; a random (seeded) subset keeps the PNG quick
    max_correspondences_drawn: int = 2_000
    inlier_radius: float = 0.6  # m, as LGR's acceptance radius
    point_size: float = 0.3
    figure_inches: tuple[float, float] = (14.0, 7.0)
    dpi: int = 110
    source_colour: str = "#f28e2b"
    target_colour: str = "#4e79a7"
    seed: int = 0


def mean_nearest_neighbor_distance(
    source: np.ndarray, target: np.ndarray, transform: np.ndarray
) -> float:
    """Mean distance (m) from each moved source point to its nearest target point.

    source: (N, 3), target: (M, 3) float32; transform: (4, 4), target ~= T @ source.
    """
    moved = apply_transform(
        np.asarray(source, dtype=np.float64), np.asarray(transform, dtype=np.float64)
    )
    distances, _ = KDTree(target).query(moved, k=1)
    return float(np.mean(distances))


def _subset(points: np.ndarray, limit: int, rng: np.random.Generator) -> np.ndarray:
    if len(points) <= limit:
        return points
    return points[np.sort(rng.choice(len(points), size=limit, replace=False))]


def render_registration_bev(
    source: np.ndarray,
    target: np.ndarray,
    transform: np.ndarray,
    out_path: str | Path,
    correspondences: np.ndarray | None = None,
    title: str = "",
    config: ViewConfig = ViewConfig(),
) -> Path:
    """Write the before/after BEV PNG and return its path.

    source: (N, 3), target: (M, 3) float32; transform: (4, 4) float64 (target ~= T @ source);
    correspondences: (C, 6) [xs, ys, zs, xt, yt, zt] in the clouds' own frames, or None.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    rng = np.random.default_rng(config.seed)
    transform = np.asarray(transform, dtype=np.float64)
    source_drawn = _subset(np.asarray(source, dtype=np.float64), config.max_points_drawn, rng)
    target_drawn = _subset(np.asarray(target, dtype=np.float64), config.max_points_drawn, rng)
    moved = apply_transform(source_drawn, transform)

    figure, (before, after) = plt.subplots(
        1, 2, figsize=config.figure_inches, dpi=config.dpi, sharex=True, sharey=True
    )
    panels = ((before, source_drawn, "before (as given)"), (after, moved, "after registration"))
    for axes, source_points, label in panels:
        axes.scatter(
            target_drawn[:, 0],
            target_drawn[:, 1],
            s=config.point_size,
            c=config.target_colour,
            linewidths=0,
            label="target",
        )
        axes.scatter(
            source_points[:, 0],
            source_points[:, 1],
            s=config.point_size,
            c=config.source_colour,
            linewidths=0,
            label="source",
        )
        axes.set_title(label)
        axes.set_aspect("equal")
        axes.set_xlabel("x (m)")
        axes.set_ylabel("y (m)")
    if correspondences is not None and len(correspondences):
        chosen = _subset(
            np.asarray(correspondences, dtype=np.float64), config.max_correspondences_drawn, rng
        )
        starts = apply_transform(chosen[:, :3], transform)
        ends = chosen[:, 3:6]
        inlier = np.linalg.norm(starts - ends, axis=1) < config.inlier_radius
        segments = np.stack([starts[:, :2], ends[:, :2]], axis=1)
        colours = np.where(inlier[:, None], [[0.1, 0.7, 0.2, 0.8]], [[0.85, 0.1, 0.1, 0.6]])
        after.add_collection(LineCollection(list(segments), colors=colours, linewidths=0.6))
        after.set_title(
            f"after registration ({int(inlier.sum())}/{len(chosen)} drawn matches < "
            f"{config.inlier_radius} m)"
        )
    before.legend(loc="upper right", markerscale=12)
    if title:
        figure.suptitle(title)
    figure.tight_layout()
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out_path)
    plt.close(figure)
    return out_path
