"""LAS / LAZ (ASPRS LiDAR) through the optional laspy (+ lazrs for LAZ) dependency."""

from __future__ import annotations

import io
from types import ModuleType
from typing import Any

import numpy as np

from ugp_core.io.coordinates import finalize_xyz, writable_points
from ugp_core.io.errors import PointCloudFormatError
from ugp_core.io.limits import (
    NO_LIMITS,
    ReadLimits,
    check_declared_points,
    check_decoded_bytes,
    truncated,
)

_INSTALL_HINT = "install the las extra: pip install 'ugp[las]'"
# LAS header byte 104 is the point data format id; LAZ writers set bit 7 (bit 6 in old files).
_POINT_FORMAT_BYTE = 104
_COMPRESSED_BITS = 0xC0
_INTENSITY_RANGE = (0, np.iinfo(np.uint16).max)
_INT32_MAX = np.iinfo(np.int32).max
DEFAULT_SCALE = 1e-3  # metres per stored integer step: millimetre resolution


def _import_laspy(need_laz: bool) -> ModuleType:
    """laspy, or ImportError with the install command (a missing library is not bad content)."""
    try:
        import laspy
    except ImportError as error:
        raise ImportError(f"LAS/LAZ support needs the laspy package; {_INSTALL_HINT}") from error
    if need_laz and not laspy.LazBackend.detect_available():
        raise ImportError(f"LAZ (compressed LAS) support needs the lazrs package; {_INSTALL_HINT}")
    return laspy


def _unreadable(source: str, error: Exception) -> PointCloudFormatError:
    return PointCloudFormatError.build(
        source,
        f"unreadable LAS/LAZ data ({type(error).__name__}: {error})",
        "a complete LAS 1.0-1.4 or LAZ file",
    )


def _check_declared_size(
    data: bytes, header: Any, compressed: bool, source: str, limits: ReadLimits
) -> None:
    """The header's point count against the limits and, for uncompressed LAS, the bytes present
    (laspy would read a short file silently, or allocate 4294967295 records first)."""
    count = int(header.point_count)
    record = int(header.point_format.size)
    check_declared_points(count, limits, source, "LAS header point count")
    check_decoded_bytes(count * record, limits, source, "LAS point records")
    if not compressed:
        needed = int(header.offset_to_point_data) + count * record
        if len(data) < needed:
            raise truncated(
                source,
                "LAS file",
                len(data),
                needed,
                f"{count} points x {record}-byte records after {header.offset_to_point_data} "
                "header bytes",
            )


def decode_las(data: bytes, source: str, limits: ReadLimits = NO_LIMITS) -> np.ndarray:
    """Decode LAS or LAZ (detected from the header) scaled coordinates. -> (N, 3) float32.

    The header is read first and its point count checked before any point is read.
    """
    compressed = len(data) > _POINT_FORMAT_BYTE and bool(
        data[_POINT_FORMAT_BYTE] & _COMPRESSED_BITS
    )
    laspy = _import_laspy(need_laz=compressed)
    try:
        with laspy.open(io.BytesIO(data)) as reader:
            header = reader.header
    except Exception as error:  # laspy raises LaspyException, ValueError, struct.error...
        raise _unreadable(source, error) from error
    _check_declared_size(data, header, compressed, source, limits)
    try:
        las = laspy.read(io.BytesIO(data))
        xyz = np.stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)], axis=1)
    except MemoryError:
        raise
    except Exception as error:  # laspy and lazrs raise LaspyException, ValueError, RuntimeError...
        raise _unreadable(source, error) from error
    return finalize_xyz(xyz, source)


def encode_las(points: np.ndarray, compress: bool, scale: float = DEFAULT_SCALE) -> bytes:
    """Encode points (N, 3) or (N, 4 with intensity) as LAS 1.2 point format 0 (LAZ if compress).

    Coordinates are stored as int32 steps of ``scale`` metres from the per-axis minimum, so the
    round trip is exact to scale / 2. LAS intensity is uint16: a 4th column is rounded and must
    lie in [0, 65535] (scale KITTI-style [0, 1] reflectances before writing).
    """
    laspy = _import_laspy(need_laz=compress)
    if not scale > 0:
        raise ValueError(f"scale must be positive, got {scale}")
    values = writable_points(points).astype(np.float64)
    xyz = values[:, :3]
    offsets = np.floor(xyz.min(axis=0) / scale) * scale
    steps = np.ceil((xyz.max(axis=0) - offsets) / scale)
    if np.any(steps > _INT32_MAX):
        raise ValueError(
            f"coordinate extent {xyz.max(axis=0) - xyz.min(axis=0)} does not fit int32 steps of "
            f"{scale} m; use a larger scale"
        )
    header = laspy.LasHeader(point_format=0, version="1.2")
    header.scales = np.full(3, scale)
    header.offsets = offsets
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    if values.shape[1] == 4:
        intensity = np.rint(values[:, 3])
        low, high = _INTENSITY_RANGE
        if intensity.min() < low or intensity.max() > high:
            raise ValueError(f"LAS intensity must lie in [{low}, {high}] after rounding")
        las.intensity = intensity.astype(np.uint16)
    buffer = io.BytesIO()
    las.write(buffer, do_compress=compress)
    return buffer.getvalue()
