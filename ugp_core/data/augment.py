"""Training augmentations and the paper's robustness test variants, on RegistrationPairs.

Every operation keeps the ground truth exact: when a cloud is moved by A the pair's transform is
updated (source moved: T' = T @ inv(A); target moved: T' = A @ T); a common scale s scales the
translation of T. Noise is N(0, sigma^2) per coordinate clipped to [-3 sigma, 3 sigma]
(KITTI-Noise protocol); "sparse" is farthest point sampling to 5000 points (KITTI-Sparse).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ugp_core.data.registration_pair import RegistrationPair
from ugp_core.geometry.se3 import (
    apply_transform,
    inverse_transform,
    make_transform,
    transform_from_euler,
)


@dataclass(frozen=True)
class AugmentConfig:
    """Defaults follow the GeoTransformer KITTI recipe with UGP's full-circle yaw."""

    full_yaw: bool = True  # yaw uniform over [0, 2 pi)
    max_tilt_deg: float = 3.0  # roll and pitch uniform in [-max, max]
    scale_range: tuple[float, float] = (0.8, 1.2)  # common to both clouds
    max_shift: float = 2.0  # per-axis uniform shift of the rotated cloud (m)
    noise_sigma: float = 0.01  # m; 0 disables
    noise_clip_sigmas: float = 3.0
    rotated_cloud: str = "either"  # "source", "target" or "either" (coin flip)


@dataclass(frozen=True)
class RobustnessVariant:
    """A test-time corruption of both clouds: noise_sigma > 0 adds clipped Gaussian noise,
    num_points subsamples each cloud with farthest point sampling; keep_share < 1 keeps that
    share of the returns at random, min_range drops those within it (m, horizontally, from the
    sensor at the origin), and falloff (start, scale) also drops a return r m away with
    probability 1 - exp(-((r - start) / scale)^2): the far field of real scans."""

    name: str
    noise_sigma: float = 0.0
    num_points: int | None = None
    keep_share: float = 1.0
    min_range: float = 0.0
    falloff: tuple[float, float] | None = None


PAPER_VARIANTS: dict[str, RobustnessVariant] = {
    v.name: v
    for v in (
        RobustnessVariant("clean"),
        RobustnessVariant("noise-0.01", noise_sigma=0.01),
        RobustnessVariant("noise-0.03", noise_sigma=0.03),
        RobustnessVariant("noise-0.05", noise_sigma=0.05),
        RobustnessVariant("sparse-5000", num_points=5000),
    )
}
# Real-scan conditions (not the paper's): a SLAM keyframe (FAST-LIO keeps every n-th return and
# none near the car), and one whose far field also thins out as MulRan's does (voxelised, its
# keyframes keep ~650-1350 points between 20 and 40 m, a simulated OS1-64 3600-8000).
REAL_SCAN_VARIANTS: dict[str, RobustnessVariant] = {
    v.name: v
    for v in (
        RobustnessVariant("keyframe", keep_share=0.2, min_range=4.0),
        RobustnessVariant(
            "keyframe-far-falloff", keep_share=0.2, min_range=4.0, falloff=(8.0, 14.0)
        ),
    )
}


def thin_like_real_scan(
    points: np.ndarray, variant: RobustnessVariant, rng: np.random.Generator
) -> np.ndarray:
    """The returns of (N, 3) `points` (sensor at the origin) that `variant`'s keep_share,
    min_range and falloff keep, at least one."""
    ranges = np.hypot(points[:, 0], points[:, 1])
    keep_probability = np.full(len(points), variant.keep_share)
    if variant.falloff is not None:
        start, scale = variant.falloff
        keep_probability *= np.exp(-((np.clip(ranges - start, 0.0, None) / scale) ** 2))
    keep = (rng.random(len(points)) < keep_probability) & (ranges >= variant.min_range)
    return points[keep] if keep.any() else points[np.argsort(ranges)[-1:]]


def random_yaw_tilt_rotation(
    rng: np.random.Generator, max_tilt_deg: float, full_yaw: bool = True
) -> np.ndarray:
    """(3, 3) float64: Rz(yaw) @ Ry(pitch) @ Rx(roll), yaw uniform on the circle (or 0)."""
    roll, pitch = np.deg2rad(rng.uniform(-max_tilt_deg, max_tilt_deg, 2))
    yaw = rng.uniform(0.0, 2.0 * np.pi) if full_yaw else 0.0
    return transform_from_euler(roll, pitch, yaw)[:3, :3]


def add_clipped_noise(
    points: np.ndarray, sigma: float, rng: np.random.Generator, clip_sigmas: float = 3.0
) -> np.ndarray:
    """points (N, 3) + N(0, sigma^2) per coordinate clipped to +-clip_sigmas * sigma; keeps
    dtype."""
    noise = np.clip(rng.normal(0.0, sigma, points.shape), -clip_sigmas * sigma, clip_sigmas * sigma)
    return (points + noise).astype(points.dtype, copy=False)


def farthest_point_sampling(
    points: np.ndarray, num_samples: int, start_index: int = 0
) -> np.ndarray:
    """Indices (min(num_samples, N),) int64 of a farthest point sampling of (N, 3) points.

    Greedy: each pick is the point farthest from all picks so far (exact, O(N * num_samples),
    vectorised over N with preallocated float32 buffers). With fewer than num_samples points,
    all indices are returned.
    """
    points = np.asarray(points, np.float32)
    count = len(points)
    if num_samples >= count:
        return np.arange(count, dtype=np.int64)
    x, y, z = (np.ascontiguousarray(points[:, axis]) for axis in range(3))
    nearest = np.full(count, np.inf, np.float32)
    squared = np.empty(count, np.float32)
    scratch = np.empty(count, np.float32)
    selected = np.empty(num_samples, np.int64)
    current = start_index
    for k in range(num_samples):
        selected[k] = current
        px, py, pz = points[current]
        np.subtract(x, px, out=squared)
        np.multiply(squared, squared, out=squared)
        np.subtract(y, py, out=scratch)
        np.multiply(scratch, scratch, out=scratch)
        np.add(squared, scratch, out=squared)
        np.subtract(z, pz, out=scratch)
        np.multiply(scratch, scratch, out=scratch)
        np.add(squared, scratch, out=squared)
        np.minimum(nearest, squared, out=nearest)
        current = int(nearest.argmax())
    return selected


def augment_pair(
    pair: RegistrationPair, rng: np.random.Generator, config: AugmentConfig = AugmentConfig()
) -> RegistrationPair:
    """Random rotation + shift of one cloud, common scale, noise on both; GT kept exact."""
    motion = make_transform(
        random_yaw_tilt_rotation(rng, config.max_tilt_deg, config.full_yaw),
        rng.uniform(-config.max_shift, config.max_shift, 3),
    )
    which = config.rotated_cloud
    if which == "either":
        which = "source" if rng.random() < 0.5 else "target"
    source, target, transform = pair.source, pair.target, pair.transform
    if which == "source":
        source = apply_transform(source, motion)
        transform = transform @ inverse_transform(motion)
    else:
        target = apply_transform(target, motion)
        transform = motion @ transform
    scale = rng.uniform(*config.scale_range)
    source, target = (source * scale).astype(np.float32), (target * scale).astype(np.float32)
    transform = transform.copy()
    transform[:3, 3] *= scale
    if config.noise_sigma > 0:
        source = add_clipped_noise(source, config.noise_sigma, rng, config.noise_clip_sigmas)
        target = add_clipped_noise(target, config.noise_sigma, rng, config.noise_clip_sigmas)
    return replace(pair, source=source, target=target, transform=transform)


def apply_variant(
    pair: RegistrationPair, variant: RobustnessVariant, rng: np.random.Generator
) -> RegistrationPair:
    """The pair as seen under a robustness protocol (thinned, sparse and/or noisy, in that
    order); GT unchanged."""
    source, target = pair.source, pair.target
    if variant.keep_share < 1.0 or variant.min_range > 0.0 or variant.falloff is not None:
        source, target = (
            thin_like_real_scan(source, variant, rng),
            thin_like_real_scan(target, variant, rng),
        )
    if variant.num_points is not None:
        source = source[
            farthest_point_sampling(source, variant.num_points, int(rng.integers(len(source))))
        ]
        target = target[
            farthest_point_sampling(target, variant.num_points, int(rng.integers(len(target))))
        ]
    if variant.noise_sigma > 0:
        source = add_clipped_noise(source, variant.noise_sigma, rng)
        target = add_clipped_noise(target, variant.noise_sigma, rng)
    return replace(pair, source=source, target=target)
