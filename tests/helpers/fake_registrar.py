"""A deterministic fake registrar for the service, batch, eval and view tests. Holds no tests.

It registers index-aligned clouds with a Kabsch fit (target row i ~= T @ source row i), so on
pairs built that way (tests' make_pair, the synthetic KITTI drives of helpers/batch_drives.py) it
recovers the true transform exactly. It implements ugp_core.pipeline.interfaces.ServableRegistrar,
counts its encode calls, and can be slowed (encode_delay_s, or UGP_TEST_ENCODE_DELAY_S for
make_fake_registrar) or held back (release).

Subprocesses and Ray actors build it by reference: `--registrar-factory FACTORY` with TESTS_DIR
on their PYTHONPATH.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ugp_core.config import DEFAULT_ESTIMATOR
from ugp_core.pipeline.errors import InvalidPointCloud
from ugp_core.pipeline.registration import Registration

TESTS_DIR = Path(__file__).resolve().parents[1]
FACTORY = "helpers.fake_registrar:make_fake_registrar"
ENCODE_DELAY_ENV = "UGP_TEST_ENCODE_DELAY_S"
FAKE_MIN_POINTS = 16
INLIER_RADIUS_M = 0.1


@dataclass(frozen=True)
class FakeEncoding:
    points: np.ndarray  # (N, 3) float32

    @property
    def nbytes(self) -> int:
        return int(self.points.nbytes)


def kabsch(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(4, 4) float64 T minimising sum ||T @ source_i - target_i||^2; source, target (n, 3)."""
    src, tgt = source.astype(np.float64), target.astype(np.float64)
    src_mean, tgt_mean = src.mean(axis=0), tgt.mean(axis=0)
    u, _, vt = np.linalg.svd((src - src_mean).T @ (tgt - tgt_mean))
    sign = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    rotation = vt.T @ np.diag([1.0, 1.0, sign]) @ u.T
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = tgt_mean - rotation @ src_mean
    return transform


class FakeRegistrar:
    """Kabsch on index-aligned points; counts encodes (thread-safe).

    encode_delay_s makes every encode slow (overload and kill-and-resume tests); `release` (if
    given) must be set before any encode proceeds (readiness tests). Metadata holds numpy values
    on purpose: whoever serialises it must convert them.
    """

    def __init__(
        self,
        encode_delay_s: float = 0.0,
        min_points: int = FAKE_MIN_POINTS,
        release: threading.Event | None = None,
    ) -> None:
        self.encode_delay_s = encode_delay_s
        self.min_points = min_points
        self.release = release
        self.metadata = {
            "name": "fake-kabsch",
            "version": "test",
            "voxel_size": np.float32(0.3),
            "limits": np.arange(3),
        }
        self.encode_calls = 0
        self.encodes_running = 0
        self.most_encodes_running = 0  # the largest number of encodes that overlapped in time
        self._lock = threading.Lock()

    def encode(self, points: np.ndarray) -> FakeEncoding:
        """points: (N, 3) float. Raises ValueError (as the real pipeline does) for too few or
        coincident points."""
        if self.release is not None:
            self.release.wait()
        with self._lock:
            self.encode_calls += 1
            self.encodes_running += 1
            self.most_encodes_running = max(self.most_encodes_running, self.encodes_running)
        try:
            return self._encode(points)
        finally:
            with self._lock:
                self.encodes_running -= 1

    def _encode(self, points: np.ndarray) -> FakeEncoding:
        time.sleep(self.encode_delay_s)
        if len(points) < self.min_points:
            raise InvalidPointCloud.build(
                "points", f"too few points: {len(points)}", f"at least {self.min_points}"
            )
        if np.ptp(points, axis=0).max() == 0.0:
            raise InvalidPointCloud.build("points", "all points coincide", "a cloud with extent")
        return FakeEncoding(np.asarray(points, np.float32).copy())

    def match(
        self,
        source: FakeEncoding,
        target: FakeEncoding,
        estimator: str = DEFAULT_ESTIMATOR,
        return_correspondences: bool = False,
        refine: bool = True,  # unused: the fake has no refinement stage
        fallback: bool = True,  # unused: the fake has one estimator
    ) -> Registration:
        start = time.perf_counter()
        count = min(len(source.points), len(target.points))
        src, tgt = source.points[:count], target.points[:count]
        transform = kabsch(src, tgt)
        moved = src.astype(np.float64) @ transform[:3, :3].T + transform[:3, 3]
        inliers = int((np.linalg.norm(moved - tgt, axis=1) < INLIER_RADIUS_M).sum())
        confidence = inliers / count
        return Registration(
            transform=transform,
            ok=confidence > 0.5,
            confidence=confidence,
            inliers=inliers,
            num_correspondences=count,
            timings_ms={"estimate": (time.perf_counter() - start) * 1000.0},
            estimator=estimator,
            correspondences=np.hstack([src, tgt]).astype(np.float32)
            if return_correspondences
            else None,
        )


def make_fake_registrar() -> FakeRegistrar:
    """The --registrar-factory entry point (subprocesses, Ray actors)."""
    return FakeRegistrar(encode_delay_s=float(os.environ.get(ENCODE_DELAY_ENV, "0")))
