"""Header-declared sizes are checked before allocation: each hostile header is refused at once.

Every case is a few hundred bytes claiming a huge cloud; without the checks each one reached a
MemoryError, a ValueError or a multi-gigabyte allocation.
"""

from __future__ import annotations

import io
import resource
import struct

import numpy as np
import pytest

from ugp_core.io import (
    DeclaredSizeError,
    PointCloudFormatError,
    ReadLimits,
    encode_points,
    read_points,
)

LIMITS = ReadLimits(max_points=500_000, max_decoded_bytes=64 * 1024 * 1024)
POINTS = np.arange(30, dtype=np.float32).reshape(10, 3)
LAS_LEGACY_COUNT_OFFSET = 107  # uint32 "number of point records" in the LAS 1.2 header


def _npy_header(shape: tuple[int, ...]) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buffer, {"descr": "<f4", "fortran_order": False, "shape": shape}
    )
    return buffer.getvalue()


def _ply_list_vertex(count: int) -> bytes:
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {count}\nproperty float x\nproperty float y\nproperty float z\n"
        "property list uchar int extra\nend_header\n"
    )
    return header.encode() + struct.pack("<fffB", 1, 2, 3, 0)


def _las_with_count(fmt: str, count: int) -> bytes:
    data = bytearray(encode_points(POINTS, fmt))
    struct.pack_into("<I", data, LAS_LEGACY_COUNT_OFFSET, count)
    return bytes(data)


def _pcd_compressed(points: int, compressed: bytes, raw_size: int) -> bytes:
    header = (
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {points}\nHEIGHT 1\nPOINTS {points}\nDATA binary_compressed\n"
    )
    return header.encode() + struct.pack("<II", len(compressed), raw_size) + compressed


HOSTILE = {
    "npy shape 1e12": (_npy_header((10**12, 3)), "npy"),
    "ply list vertex 1e12": (_ply_list_vertex(10**12), "ply"),
    "ply list vertex 1e26": (_ply_list_vertex(10**26), "ply"),
    "las count 4294967295": (_las_with_count("las", 4294967295), "las"),
    "laz count 4294967295": (_las_with_count("laz", 4294967295), "laz"),
    "laz count 5e6": (_las_with_count("laz", 5_000_000), "laz"),
    "pcd compressed 1e8": (
        _pcd_compressed(10**8, b"\x00a" + b"\xe0\xff\x00" * 50, 12 * 10**8),
        "pcd",
    ),
    "pcd width x height": (
        b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 100000\nHEIGHT 100000\nDATA ascii\n1 2 3\n",
        "pcd",
    ),
}


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_declared_count_beyond_the_limit_is_refused_before_decoding(case):
    data, fmt = HOSTILE[case]
    peak_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(DeclaredSizeError) as info:
        read_points(data, fmt, limits=LIMITS)
    assert info.value.limit_name in ("max_points", "max_decoded_bytes")
    assert "declares" in info.value.problem and "at most" in info.value.expected
    grown_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - peak_before
    assert grown_kib < 50 * 1024, f"{case}: peak RSS grew {grown_kib} KiB"


@pytest.mark.parametrize(
    "case",
    ["npy shape 1e12", "ply list vertex 1e12", "ply list vertex 1e26", "las count 4294967295"],
)
def test_without_limits_the_bytes_present_bound_the_declared_count(case):
    data, fmt = HOSTILE[case]
    with pytest.raises(PointCloudFormatError, match="truncated file"):
        read_points(data, fmt)


def test_las_truncated_to_half_its_points_is_refused():
    data = encode_points(POINTS, "las")
    with pytest.raises(PointCloudFormatError, match="truncated file: LAS file"):
        read_points(data[: len(data) - 5 * 20], "las")


@pytest.mark.parametrize("length", ["-1", "1.5", "9"])
def test_ascii_ply_bad_list_length_is_refused(length):
    data = (
        "ply\nformat ascii 1.0\nelement vertex 2\nproperty list uchar int extra\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
        f"0 1 2 3\n{length} 7 1 2 3\n"
    ).encode()
    with pytest.raises(PointCloudFormatError, match="row 1"):
        read_points(data, "ply")


def test_ascii_ply_lists_are_parsed_per_row():
    data = (
        b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
        b"property list uchar int extra\nproperty float y\nproperty float z\nend_header\n"
        b"1 0 2 3\n4 2 9 9 5 6\n\n7 1 9 8 9\n"
    )
    np.testing.assert_array_equal(
        read_points(data, "ply"), np.array([[1, 2, 3], [4, 5, 6], [7, 8, 9]], np.float32)
    )


def test_binary_ply_uniform_and_ragged_lists_agree():
    header = (
        b"ply\nformat binary_little_endian 1.0\nelement face 2\nproperty list uchar int idx\n"
        b"element vertex 2\nproperty float x\nproperty list uchar uchar tag\nproperty float y\n"
        b"property float z\nend_header\n"
    )
    faces_uniform = (b"\x01" + struct.pack("<i", 0)) * 2
    faces_ragged = b"\x00" + b"\x02" + struct.pack("<ii", 0, 1)
    vertices = struct.pack("<fBBff", 1, 1, 9, 2, 3) + struct.pack("<fBBff", 4, 1, 9, 5, 6)
    expected = np.array([[1, 2, 3], [4, 5, 6]], np.float32)
    for faces in (faces_uniform, faces_ragged):
        np.testing.assert_array_equal(read_points(header + faces + vertices, "ply"), expected)
