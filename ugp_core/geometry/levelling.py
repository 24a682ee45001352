"""Levelling a scan: the rotation that turns its ground plane's normal onto +z.

A car-mounted LiDAR is rarely level with the road: mounts tilt by a few degrees, and SLAM
front-ends hand out scans in an IMU or body frame (MulRan's keyframes are pitched by 1-4 deg).
The encoder is not tilt-invariant (KPConv kernels and the BEV image have an up direction), and
two scans of one road tilted alike still disagree: a ground point 10 m ahead of one sensor sits
10 m behind the other, so a pitch of 3 deg moves it by +0.5 m in one scan and -0.5 m in the
other. Levelling both scans before the network removes that disagreement; registration stays in
the raw frames (the encoding's points are rotated back, see ugp_core.pipeline.encoding).

The ground is estimated from the lowest return of each 2 m cell around the sensor: the densest
thin slab over a grid of slopes, then a trimmed least-squares plane fit. Deterministic (no random
sampling) and a few milliseconds per scan.
Scans whose ground cannot be found, whose estimated tilt exceeds MAX_TILT_DEG (not a
car-mounted scan of a road) or is below MIN_TILT_DEG (level enough), are left as they are.
"""

from __future__ import annotations

import numpy as np

CELL_SIZE = 2.0  # m; cells of the lowest-return grid
MIN_RADIUS = 3.0  # m; the ego vehicle and its shadow are inside
MAX_RADIUS = 30.0  # m; farther cells are few returns and often terrain beyond the road
TRIM_THRESHOLDS = (0.5, 0.25, 0.12)  # m; plane residuals kept by the successive refits
MIN_GROUND_CELLS = 30
GROUND_BAND = 0.25  # m; a cell within it of the plane sees the ground (kerbs, rough verges)
MIN_GROUND_SHARE = 0.3  # of the cells with a return
MAX_TILT_DEG = 10.0
# Smaller tilts are left alone: the network was trained on mounts tilted by up to 3 deg, and
# rotating a level scan by the fit's noise (~0.05 deg) gains nothing.
MIN_TILT_DEG = 0.5
# Slope grid of the coarse search: a 1 deg error lifts a cell 30 m out by 0.5 m, which the first
# (0.5 m) trim still keeps, and the least-squares refits take it from there.
SEARCH_STEP_DEG = 2.0


def _lowest_per_cell(points: np.ndarray) -> np.ndarray:
    """(C, 3) float64: for each CELL_SIZE cell of the ring MIN_RADIUS..MAX_RADIUS around the
    origin that holds some of `points` (N, 3), its centre's x, y and its lowest z."""
    radius_sq = points[:, 0] ** 2 + points[:, 1] ** 2
    ring = points[(radius_sq >= MIN_RADIUS**2) & (radius_sq <= MAX_RADIUS**2)]
    if len(ring) == 0:
        return np.zeros((0, 3))
    cells = np.floor(ring[:, :2] / CELL_SIZE).astype(np.int64)
    span = int(2 * MAX_RADIUS / CELL_SIZE) + 2  # cells per row of the ring's bounding square
    keys = (cells[:, 0] + span) * (2 * span) + (cells[:, 1] + span)
    order = np.argsort(keys)
    keys = keys[order]
    starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
    lowest_z = np.minimum.reduceat(ring[order, 2], starts).astype(np.float64)
    centres = (cells[order[starts]] + 0.5) * CELL_SIZE
    return np.column_stack([centres, lowest_z])


def _initial_plane(lowest: np.ndarray) -> np.ndarray:
    """(a, b, c) of the plane z = a x + b y + c, among slopes on a SEARCH_STEP_DEG grid up to
    MAX_TILT_DEG each way, that has the most cells' lowest returns (C, 3) within
    TRIM_THRESHOLDS[0] / 2.

    An exhaustive coarse search, not a fit: walls and trees only ever lift a cell's lowest
    return, so the densest thin slab is the road even where most cells see something else."""
    angles = np.radians(np.arange(-MAX_TILT_DEG, MAX_TILT_DEG + 1e-6, SEARCH_STEP_DEG))
    slopes = np.tan(angles)
    a, b = (grid.ravel() for grid in np.meshgrid(slopes, slopes, indexing="ij"))
    heights = lowest[None, :, 2] - a[:, None] * lowest[None, :, 0] - b[:, None] * lowest[None, :, 1]
    bin_size = TRIM_THRESHOLDS[0] / 5
    low = heights.min()
    bins = np.floor((heights - low) / bin_size).astype(np.int64)
    num_bins = int(bins.max()) + 5
    flat = (bins + num_bins * np.arange(len(a))[:, None]).ravel()
    counts = np.bincount(flat, minlength=len(a) * num_bins).reshape(len(a), num_bins)
    window = np.cumsum(counts, axis=1)
    window[:, 5:] -= window[:, :-5].copy()  # counts of 5 consecutive bins ending at each bin
    best, end = np.unravel_index(int(np.argmax(window)), window.shape)
    centre = low + (end - 2) * bin_size  # middle of the 5-bin window ending at bin `end`
    return np.array([a[best], b[best], centre])


def _fit_plane(lowest: np.ndarray) -> tuple[np.ndarray, int] | None:
    """Trimmed least squares z = a x + b y + c over the cells' lowest returns (C, 3), from
    _initial_plane: the unit normal (3,) with n_z > 0 and the number of cells within GROUND_BAND
    of the plane, or None when too few cells stay."""
    design = np.column_stack([lowest[:, 0], lowest[:, 1], np.ones(len(lowest))])
    coefficients = _initial_plane(lowest)
    for threshold in TRIM_THRESHOLDS:
        keep = np.abs(lowest[:, 2] - design @ coefficients) <= threshold
        if keep.sum() < MIN_GROUND_CELLS:
            return None
        coefficients = np.linalg.lstsq(design[keep], lowest[keep, 2], rcond=None)[0]
    keep = np.abs(lowest[:, 2] - design @ coefficients) <= GROUND_BAND
    normal = np.array([-coefficients[0], -coefficients[1], 1.0])
    return normal / np.linalg.norm(normal), int(keep.sum())


def _rotation_onto_z(normal: np.ndarray) -> np.ndarray:
    """(3, 3) float64: the smallest rotation taking unit `normal` (n_z > 0) onto +z (no yaw)."""
    axis = np.cross(normal, [0.0, 0.0, 1.0])
    sine, cosine = np.linalg.norm(axis), float(normal[2])
    if sine < 1e-12:
        return np.eye(3)
    k = axis / sine
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + sine * cross + (1.0 - cosine) * cross @ cross


def levelling_rotation(points: np.ndarray) -> np.ndarray:
    """points (N, 3) of one scan in its sensor frame -> (3, 3) float64 rotation R such that
    `points @ R.T` has its ground plane horizontal; the identity when no ground plane is found
    or its tilt is outside MIN_TILT_DEG..MAX_TILT_DEG."""
    lowest = _lowest_per_cell(np.asarray(points))
    if len(lowest) < MIN_GROUND_CELLS:
        return np.eye(3)
    fit = _fit_plane(lowest)
    if fit is None:
        return np.eye(3)
    normal, ground_cells = fit
    if ground_cells < MIN_GROUND_SHARE * len(lowest):
        return np.eye(3)
    tilt = np.degrees(np.arccos(np.clip(normal[2], -1.0, 1.0)))
    if not MIN_TILT_DEG <= tilt <= MAX_TILT_DEG:
        return np.eye(3)
    return _rotation_onto_z(normal)
