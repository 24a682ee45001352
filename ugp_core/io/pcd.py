"""PCD point clouds (PCL / Open3D): ascii, binary and binary_compressed (LZF) data sections."""

from __future__ import annotations

import struct

import numpy as np

from ugp_core.io.ascii_table import parse_numbers, text_rows
from ugp_core.io.coordinates import finalize_xyz, writable_points
from ugp_core.io.errors import PointCloudFormatError
from ugp_core.io.limits import NO_LIMITS, ReadLimits, check_declared_points, check_decoded_bytes
from ugp_core.io.lzf import lzf_compress, lzf_decompress
from ugp_core.io.pcd_header import DATA_MODES, XYZ, PcdHeader, parse_pcd_header

# binary_compressed data starts with two little-endian uint32: compressed and raw byte counts.
_COMPRESSED_PREFIX = struct.Struct("<II")
_WRITTEN_FIELDS = ("x", "y", "z", "intensity")
# 9 significant digits round-trip every float32 exactly.
_ASCII_FLOAT_FORMAT = "%.9g"


def _byte_count_error(
    source: str, what: str, actual: int, expected: int, detail: str
) -> PointCloudFormatError:
    problem = "truncated file" if actual < expected else "byte count mismatch"
    return PointCloudFormatError.build(
        source, f"{problem}: {what} has {actual} bytes", f"{expected} bytes ({detail})"
    )


def _decode_ascii(data: bytes, header: PcdHeader, source: str) -> np.ndarray:
    block = data[header.data_offset :]
    if not block.isascii():
        raise PointCloudFormatError.build(
            source,
            "PCD ascii data section contains non-ASCII bytes",
            "whitespace-separated numbers",
        )
    rows = text_rows(block)
    if len(rows) != header.points:
        problem = "truncated file: " if len(rows) < header.points else ""
        raise PointCloudFormatError.build(
            source,
            f"{problem}PCD ascii data has {len(rows)} rows",
            f"{header.points} rows (POINTS)",
        )
    per_row = header.values_per_point
    wrong = np.flatnonzero(rows.tokens != per_row)
    if wrong.size:
        raise PointCloudFormatError.build(
            source,
            f"wrong field count: PCD ascii row {wrong[0]} has {rows.tokens[wrong[0]]} values",
            f"{per_row} values per row (FIELDS {' '.join(header.fields)} with COUNT "
            f"{' '.join(map(str, header.counts))})",
        )
    values = parse_numbers(block, header.points * per_row)
    if values is None:
        raise PointCloudFormatError.build(
            source, "PCD ascii data has a non-numeric value", "numbers only"
        )
    columns = [header.value_offset(index) for index in header.xyz_indices()]
    return values.reshape(header.points, per_row)[:, columns]


def _decode_binary(data: bytes, header: PcdHeader, source: str) -> np.ndarray:
    available = len(data) - header.data_offset
    expected = header.points * header.record_size
    if available != expected:
        raise _byte_count_error(
            source,
            "PCD binary data",
            available,
            expected,
            f"{header.points} points x {header.record_size}-byte records",
        )
    indices = header.xyz_indices()
    xyz_dtype = np.dtype(
        {
            "names": list(XYZ),
            "formats": [header.dtypes[index] for index in indices],
            "offsets": [header.byte_offset(index) for index in indices],
            "itemsize": header.record_size,
        }
    )
    records = np.frombuffer(data, dtype=xyz_dtype, count=header.points, offset=header.data_offset)
    return np.stack([records[name] for name in XYZ], axis=1)


def _decode_binary_compressed(
    data: bytes, header: PcdHeader, source: str, limits: ReadLimits
) -> np.ndarray:
    start = header.data_offset + _COMPRESSED_PREFIX.size
    if len(data) < start:
        raise PointCloudFormatError.build(
            source,
            "truncated file: PCD binary_compressed data ends before its size prefix",
            "two uint32 sizes (compressed, uncompressed) after the DATA line",
        )
    compressed_size, raw_size = _COMPRESSED_PREFIX.unpack_from(data, header.data_offset)
    available = len(data) - start
    if available != compressed_size:
        raise _byte_count_error(
            source,
            "PCD binary_compressed payload",
            available,
            compressed_size,
            "the compressed size stored after the DATA line",
        )
    expected_raw = header.points * header.record_size
    check_decoded_bytes(raw_size, limits, source, "PCD binary_compressed uncompressed size")
    if raw_size != expected_raw:
        raise PointCloudFormatError.build(
            source,
            f"byte count mismatch: binary_compressed uncompressed size is {raw_size} bytes",
            f"{expected_raw} bytes ({header.points} points x {header.record_size}-byte records)",
        )
    try:
        raw = lzf_decompress(data[start:], raw_size)
    except ValueError as error:
        raise PointCloudFormatError.build(
            source, f"corrupt LZF data in binary_compressed section ({error})", "a valid LZF stream"
        ) from None
    # Decompressed layout is field-major: all points' values of field 0, then field 1, ...
    columns = []
    for index in header.xyz_indices():
        dtype, count = header.dtypes[index], header.counts[index]
        block = np.frombuffer(
            raw,
            dtype=dtype,
            count=header.points * count,
            offset=header.points * header.byte_offset(index),
        )
        columns.append(block.reshape(header.points, count)[:, 0])
    return np.stack(columns, axis=1)


_DECODERS = {"ascii": _decode_ascii, "binary": _decode_binary}


def decode_pcd(data: bytes, source: str, limits: ReadLimits = NO_LIMITS) -> np.ndarray:
    """Decode a PCD file with any field order, extra fields and COUNT > 1. -> (N, 3) float32.

    x, y, z are the first elements of the first fields of those names (any TYPE/SIZE). POINTS
    (WIDTH x HEIGHT) and the binary_compressed sizes are checked against ``limits`` and the
    bytes present before anything is decoded.
    """
    header = parse_pcd_header(data, source)
    check_declared_points(header.points, limits, source, "PCD POINTS")
    if header.points == 0:
        return finalize_xyz(np.empty((0, 3), dtype=np.float32), source)
    if header.data == "binary_compressed":
        xyz = _decode_binary_compressed(data, header, source, limits)
    else:
        xyz = _DECODERS[header.data](data, header, source)
    return finalize_xyz(xyz, source)


def encode_pcd(points: np.ndarray, data: str = "binary") -> bytes:
    """Encode points (N, 3) or (N, 4 with intensity) as float32 PCD fields x y z [intensity].

    data: "ascii", "binary" or "binary_compressed" (LZF, readable by PCL and Open3D).
    """
    if data not in DATA_MODES:
        raise ValueError(f"PCD data mode must be one of {', '.join(DATA_MODES)}, got {data!r}")
    values = writable_points(points)
    count, columns = values.shape
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\n"
        "VERSION 0.7\n"
        f"FIELDS {' '.join(_WRITTEN_FIELDS[:columns])}\n"
        f"SIZE {' '.join(['4'] * columns)}\n"
        f"TYPE {' '.join(['F'] * columns)}\n"
        f"COUNT {' '.join(['1'] * columns)}\n"
        f"WIDTH {count}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {count}\nDATA {data}\n"
    ).encode("ascii")
    little_endian = values.astype("<f4", copy=False)
    if data == "ascii":
        lines = "\n".join(
            " ".join(_ASCII_FLOAT_FORMAT % value for value in row) for row in little_endian.tolist()
        )
        return header + lines.encode("ascii") + b"\n"
    if data == "binary":
        return header + little_endian.tobytes()
    raw = np.ascontiguousarray(little_endian.T).tobytes()
    compressed = lzf_compress(raw)
    return header + _COMPRESSED_PREFIX.pack(len(compressed), len(raw)) + compressed
