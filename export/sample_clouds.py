"""Default real-geometry clouds for tracing and the parity check: analytic 64-beam scans
(ugp_core/data/analytic_scan.py: ground rings, cars, buildings, poles, trees, range noise) at
reduced angular resolution and range, so export + parity stay within CI's time budget on 2 CPU
cores.

The two parity clouds are the same scene at two azimuth resolutions (different sizes at every
pyramid stage, and a pair whose coarse matches are meaningful); the tracing cloud is another scene
at a third size. Pass real scans instead through `ugp export --parity-clouds`.
"""

from __future__ import annotations

import numpy as np

from ugp_core.data.analytic_scan import ScanConfig, analytic_scan

PARITY_SCENE_SEED = 7
TRACE_SCENE_SEED = 3
PARITY_AZIMUTHS = (450, 700)
TRACE_AZIMUTHS = 360
# A 40 m scene: the dense core of a 64-beam scan, ~3-4k superpoint-level points fewer than a full
# one.
SCENE = dict(
    max_range=40.0, scene_half_extent=40.0, num_cars=25, num_buildings=4, num_poles=30, num_trees=60
)


def synthetic_scan_sample(seed: int, num_azimuths: int) -> np.ndarray:
    """(N, 3) float32 scan of scene `seed` (SCENE layout) with `num_azimuths` columns x 64 beams;
    the same seed gives the same scene at any resolution."""
    return analytic_scan(seed, ScanConfig(num_azimuths=num_azimuths, **SCENE))


def parity_clouds() -> list[tuple[str, np.ndarray]]:
    """[(name, (N, 3) float32)] x 2: one scene, two densities."""
    return [
        (f"scan{PARITY_SCENE_SEED}-az{a}", synthetic_scan_sample(PARITY_SCENE_SEED, a))
        for a in PARITY_AZIMUTHS
    ]


def trace_cloud() -> np.ndarray:
    """(N, 3) float32 cloud whose preprocessed inputs are used as the tracing example."""
    return synthetic_scan_sample(TRACE_SCENE_SEED, TRACE_AZIMUTHS)
