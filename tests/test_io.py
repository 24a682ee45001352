"""Round trips through every ugp_core.io writer/reader pair, bytes vs path input, format
detection."""

from __future__ import annotations

import io
import pickle
import struct

import laspy
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ugp_core.io import (
    SUPPORTED_FORMATS,
    PointCloudFormatError,
    encode_points,
    format_from_name,
    read_points,
    write_points,
)
from ugp_core.io.lzf import lzf_decompress

SEEDED = settings(max_examples=40, derandomize=True, deadline=None, database=None)
COORDINATE_LIMIT = 1e4  # metres; keeps LAS int32 steps of 1 mm in range

# Every writer mode whose round trip must reproduce float32 coordinates bit for bit.
EXACT_MODES = [
    ("bin", {}),
    ("npy", {}),
    ("pcd", {"data": "ascii"}),
    ("pcd", {"data": "binary"}),
    ("pcd", {"data": "binary_compressed"}),
    ("ply", {"encoding": "ascii"}),
    ("ply", {"encoding": "binary_little_endian"}),
    ("ply", {"encoding": "binary_big_endian"}),
]
MODE_IDS = [f"{fmt}-{'-'.join(options.values()) or 'default'}" for fmt, options in EXACT_MODES]


def point_arrays(max_points: int = 48, columns=(3, 4)) -> st.SearchStrategy[np.ndarray]:
    """(N, 3) or (N, 4) float32 arrays, N >= 1, finite; with repeats so LZF finds matches."""
    coordinate = st.floats(-COORDINATE_LIMIT, COORDINATE_LIMIT, width=32)
    shapes = st.tuples(st.integers(1, max_points), st.sampled_from(columns))
    return shapes.flatmap(lambda shape: hnp.arrays(np.float32, shape, elements=coordinate))


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("io")


@pytest.mark.parametrize(("fmt", "options"), EXACT_MODES, ids=MODE_IDS)
@SEEDED
@given(points=point_arrays())
def test_exact_round_trip_path_and_bytes(workdir, fmt, options, points):
    path = workdir / f"cloud.{fmt}"
    write_points(path, points, **options)
    from_path = read_points(path)
    assert from_path.dtype == np.float32 and from_path.shape == (points.shape[0], 3)
    np.testing.assert_array_equal(from_path, points[:, :3])
    content = path.read_bytes()
    assert content == encode_points(points, fmt, **options)
    np.testing.assert_array_equal(read_points(content, fmt), from_path)
    np.testing.assert_array_equal(read_points(bytearray(content), name=f"upload.{fmt}"), from_path)
    np.testing.assert_array_equal(read_points(memoryview(content), format=fmt.upper()), from_path)


@pytest.mark.parametrize("fmt", ["las", "laz"])
@settings(max_examples=20, derandomize=True, deadline=None, database=None)
@given(points=point_arrays(columns=(3,)), scale=st.sampled_from([1e-3, 1e-2]))
def test_las_round_trip_within_half_a_step(workdir, fmt, points, scale):
    path = workdir / f"cloud.{fmt}"
    write_points(path, points, scale=scale)
    decoded = read_points(path)
    assert decoded.dtype == np.float32 and decoded.shape == points.shape
    # Quantised to `scale`, then rounded to float32 on the way out.
    tolerance = scale / 2 + np.abs(points) * np.finfo(np.float32).eps * 2
    assert np.all(np.abs(decoded - points) <= tolerance)
    np.testing.assert_array_equal(read_points(path.read_bytes(), fmt), decoded)
    assert laspy.read(path).header.are_points_compressed == (fmt == "laz")


INTENSITY_POINTS = np.array(
    [[1.0, 2.0, 3.0, 0.25], [-4.5, 5.0, -6.0, 0.75], [7.0, 8.0, 9.5, 1.0]], np.float32
)


def _after(data: bytes, marker: bytes) -> bytes:
    return data[data.index(marker) + len(marker) :]


def test_bin_writes_intensity_column_or_zeros():
    records = np.frombuffer(encode_points(INTENSITY_POINTS, "bin"), "<f4").reshape(-1, 4)
    np.testing.assert_array_equal(records, INTENSITY_POINTS)
    records = np.frombuffer(encode_points(INTENSITY_POINTS[:, :3], "bin"), "<f4").reshape(-1, 4)
    np.testing.assert_array_equal(records[:, 3], np.zeros(3, np.float32))


def test_npy_keeps_all_columns_as_float32():
    array = np.load(io.BytesIO(encode_points(INTENSITY_POINTS.astype(np.float64), "npy")))
    assert array.dtype == np.float32
    np.testing.assert_array_equal(array, INTENSITY_POINTS)


def test_pcd_stores_intensity_field_in_every_mode():
    binary = encode_points(INTENSITY_POINTS, "pcd", data="binary")
    assert b"FIELDS x y z intensity\n" in binary
    body = _after(binary, b"DATA binary\n")
    np.testing.assert_array_equal(np.frombuffer(body, "<f4").reshape(-1, 4), INTENSITY_POINTS)
    compressed = _after(
        encode_points(INTENSITY_POINTS, "pcd", data="binary_compressed"), b"compressed\n"
    )
    size, raw_size = struct.unpack_from("<II", compressed)
    raw = lzf_decompress(compressed[8 : 8 + size], raw_size)
    np.testing.assert_array_equal(np.frombuffer(raw, "<f4").reshape(4, -1).T, INTENSITY_POINTS)
    ascii_body = _after(encode_points(INTENSITY_POINTS, "pcd", data="ascii"), b"DATA ascii\n")
    np.testing.assert_array_equal(
        np.loadtxt(io.BytesIO(ascii_body), dtype=np.float32), INTENSITY_POINTS
    )


@pytest.mark.parametrize(
    ("encoding", "dtype"), [("binary_little_endian", "<f4"), ("binary_big_endian", ">f4")]
)
def test_ply_stores_intensity_property(encoding, dtype):
    data = encode_points(INTENSITY_POINTS, "ply", encoding=encoding)
    assert b"property float intensity\n" in data
    body = _after(data, b"end_header\n")
    np.testing.assert_array_equal(np.frombuffer(body, dtype).reshape(-1, 4), INTENSITY_POINTS)


def test_las_stores_rounded_uint16_intensity():
    points = INTENSITY_POINTS.copy()
    points[:, 3] = [0.0, 1234.4, 65535.0]
    las = laspy.read(io.BytesIO(encode_points(points, "las")))
    np.testing.assert_array_equal(np.asarray(las.intensity), [0, 1234, 65535])


def test_any_numeric_writer_input_becomes_float32():
    points = np.arange(12, dtype=np.int16).reshape(4, 3)
    np.testing.assert_array_equal(
        read_points(encode_points(points, "ply"), "ply"), points.astype(np.float32)
    )


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("scan.bin", "bin"),
        ("a/b.c/000001.BIN", "bin"),
        ("x.npy", "npy"),
        ("cloud.PCD", "pcd"),
        ("mesh.ply", "ply"),
        ("tile.las", "las"),
        ("tile.LAZ", "laz"),
    ],
)
def test_format_from_name(name, expected):
    assert format_from_name(name) == expected
    assert expected in SUPPORTED_FORMATS


def test_format_argument_overrides_extension(workdir):
    path = workdir / "points.dat"
    path.write_bytes(encode_points(INTENSITY_POINTS, "npy"))
    np.testing.assert_array_equal(read_points(path, ".NPY"), INTENSITY_POINTS[:, :3])
    write_points(workdir / "points.out", INTENSITY_POINTS, "pcd", data="ascii")
    np.testing.assert_array_equal(
        read_points(workdir / "points.out", "pcd"), INTENSITY_POINTS[:, :3]
    )


def test_error_keeps_parts_and_survives_pickling():
    error = PointCloudFormatError.build("scan.pcd", "bad thing", "good thing")
    assert isinstance(error, ValueError)
    assert str(error) == "scan.pcd: bad thing; expected good thing"
    clone = pickle.loads(pickle.dumps(error))
    assert (str(clone), clone.source, clone.problem, clone.expected) == (
        str(error),
        "scan.pcd",
        "bad thing",
        "good thing",
    )
