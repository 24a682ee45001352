"""KITTI Velodyne ``.bin``: headerless little-endian float32 records (x, y, z, intensity)."""

from __future__ import annotations

import numpy as np

from ugp_core.io.coordinates import finalize_xyz, writable_points
from ugp_core.io.errors import PointCloudFormatError
from ugp_core.io.limits import NO_LIMITS, ReadLimits, check_declared_points

_RECORD_DTYPE = np.dtype("<f4")
_VALUES_PER_RECORD = 4
_RECORD_BYTES = _VALUES_PER_RECORD * _RECORD_DTYPE.itemsize


def decode_kitti_bin(data: bytes, source: str, limits: ReadLimits = NO_LIMITS) -> np.ndarray:
    """Decode a KITTI scan. data: 16*N bytes. Returns (N, 3) float32 (intensity dropped)."""
    if len(data) % _RECORD_BYTES:
        raise PointCloudFormatError.build(
            source,
            f"size {len(data)} bytes is not a multiple of {_RECORD_BYTES} "
            f"({len(data) % _RECORD_BYTES} trailing bytes: truncated or not a KITTI scan)",
            f"{_RECORD_BYTES}-byte records of float32 x, y, z, intensity",
        )
    check_declared_points(len(data) // _RECORD_BYTES, limits, source, "KITTI .bin size")
    records = np.frombuffer(data, dtype=_RECORD_DTYPE).reshape(-1, _VALUES_PER_RECORD)
    return finalize_xyz(records[:, :3], source)


def encode_kitti_bin(points: np.ndarray) -> bytes:
    """Encode points (N, 3) or (N, 4) with intensity as the 4th column (zeros when absent)."""
    values = writable_points(points)
    records = np.zeros((values.shape[0], _VALUES_PER_RECORD), dtype=_RECORD_DTYPE)
    records[:, : values.shape[1]] = values
    return records.tobytes()
