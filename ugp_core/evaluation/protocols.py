"""The paper's experiments as evaluation presets: which conditions (table rows) to run at which
distance splits (table columns).

- cross-distance: the model as trained, tested at 10/20/30/40 m (train at 10 m is the model's
  business; the table shows how it generalises).
- cross-sensor: one row per test sensor found in the data (hdl64 = 64-beam KITTI-like, hdl32 =
  32-beam nuScenes-like, as the paper's cross-dataset tables, then every other simulated sensor)
  at 10 m; the model's training sensor is named in the title when its metadata says.
- noise: Gaussian point noise sigma 0.01/0.03/0.05 m clipped at 3 sigma, both clouds.
- sparse: farthest point sampling of both clouds to 5000 points.
- real-scan: the clouds thinned as real scans are (ugp_core.data REAL_SCAN_VARIANTS): a SLAM
  keyframe's share of the returns, then also a far field that thins out with range.
- estimator: LGR vs RANSAC vs SC^2 on the same correspondences, each with and without the final
  ICP refinement, each alone (no fallback chain: a row is one estimator's answers).
Noise and sparse variants come from ugp_core.data (PAPER_VARIANTS).
"""

from __future__ import annotations

from dataclasses import dataclass

from ugp_core.config import DEFAULT_ESTIMATOR
from ugp_core.data.augment import PAPER_VARIANTS, REAL_SCAN_VARIANTS, RobustnessVariant
from ugp_core.data.sensors import SENSORS

PAPER_DISTANCES = (10.0, 20.0, 30.0, 40.0)
CROSS_SENSOR_DISTANCES = (10.0,)
# The paper's two sensors first, then the others in table order.
CROSS_SENSORS = ("hdl64", "hdl32") + tuple(s for s in SENSORS if s not in ("hdl64", "hdl32"))


@dataclass(frozen=True)
class Condition:
    label: str  # the table row
    variant: RobustnessVariant | None = None  # test-time corruption of both clouds
    estimator: str = DEFAULT_ESTIMATOR
    sensor: str | None = None  # only sequences recorded with this sensor
    refine: bool = True  # the pipeline's final ICP stage
    # The other estimators when the answer is not ok (ugp_core.pipeline.fallback); off where a
    # row stands for one estimator.
    fallback: bool = True


@dataclass(frozen=True)
class Protocol:
    name: str
    title: str
    conditions: tuple[Condition, ...]
    distances: tuple[float, ...]


PROTOCOLS: dict[str, Protocol] = {
    protocol.name: protocol
    for protocol in (
        Protocol(
            "cross-distance", "Cross-distance generalisation", (Condition("UGP"),), PAPER_DISTANCES
        ),
        Protocol(
            "cross-sensor",
            "Cross-sensor generalisation",
            tuple(Condition(f"test on {sensor}", sensor=sensor) for sensor in CROSS_SENSORS),
            CROSS_SENSOR_DISTANCES,
        ),
        Protocol(
            "noise",
            "Robustness to point noise (sigma clipped at 3 sigma)",
            tuple(
                Condition(
                    f"UGP sigma={PAPER_VARIANTS[name].noise_sigma:g}", variant=PAPER_VARIANTS[name]
                )
                for name in ("noise-0.01", "noise-0.03", "noise-0.05")
            ),
            PAPER_DISTANCES,
        ),
        Protocol(
            "sparse",
            "Sparse input (farthest point sampling to 5000 points)",
            (Condition("UGP sparse-5000", variant=PAPER_VARIANTS["sparse-5000"]),),
            PAPER_DISTANCES,
        ),
        Protocol(
            "real-scan",
            "Real-scan thinning (SLAM keyframe: 20 % of returns, none within 4 m; then far "
            "falloff exp(-((r - 8) / 14)^2))",
            tuple(
                Condition(f"UGP {name}", variant=variant)
                for name, variant in REAL_SCAN_VARIANTS.items()
            ),
            PAPER_DISTANCES,
        ),
        Protocol(
            "estimator",
            "Estimator: LGR vs RANSAC vs SC2, with and without ICP refinement",
            (
                Condition("UGP+LGR", estimator="lgr", fallback=False),
                Condition("UGP+RANSAC", estimator="ransac", fallback=False),
                Condition("UGP+SC2", estimator="sc2", fallback=False),
                Condition("UGP+LGR, no ICP", estimator="lgr", refine=False, fallback=False),
                Condition("UGP+RANSAC, no ICP", estimator="ransac", refine=False, fallback=False),
                Condition("UGP+SC2, no ICP", estimator="sc2", refine=False, fallback=False),
            ),
            PAPER_DISTANCES,
        ),
    )
}
