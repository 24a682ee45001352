"""Every malformed-input case raises PointCloudFormatError naming the file, the problem, the
expectation."""

from __future__ import annotations

import io
import sys

import numpy as np
import pytest

from ugp_core.io import PointCloudFormatError, encode_points, read_points, write_points

POINTS = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]], np.float32)


def assert_format_error(data: bytes, name: str, *problem_parts: str) -> PointCloudFormatError:
    """Read ``data`` as file ``name``; the error must name it, each problem part, and an
    expectation."""
    with pytest.raises(PointCloudFormatError) as info:
        read_points(data, name=name)
    message = str(info.value)
    assert message.startswith(f"{name}: "), message
    for part in problem_parts:
        assert part in message, message
    assert "; expected " in message, message
    return info.value


def _npy(array: np.ndarray, allow_pickle: bool = False) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=allow_pickle)
    return buffer.getvalue()


def _pcd(*lines: str, body: bytes = b"") -> bytes:
    return ("\n".join(lines) + "\n").encode("ascii") + body


XYZ_HEADER = ("FIELDS x y z", "SIZE 4 4 4", "TYPE F F F", "COUNT 1 1 1")


def _pcd_xyz(points: int, mode: str, body: bytes) -> bytes:
    return _pcd(
        *XYZ_HEADER, f"WIDTH {points}", "HEIGHT 1", f"POINTS {points}", f"DATA {mode}", body=body
    )


def _ply(*lines: str, body: bytes = b"") -> bytes:
    return ("\n".join(("ply",) + lines + ("end_header",)) + "\n").encode("ascii") + body


PLY_XYZ = ("element vertex 3", "property float x", "property float y", "property float z")
WITH_NAN = np.array(
    [[0, 0, 0], [1, 1, 1], [np.nan, 0, 0], [0, np.inf, 0], [2, 2, 2], [0, 0, -np.inf]], np.float32
)
NAN_PROBLEM = ("3 of 6 rows have NaN/inf", "first bad row index 2")


# --- KITTI .bin -----------------------------------------------------------------------------


def test_bin_size_not_a_multiple_of_16():
    assert_format_error(POINTS.tobytes()[:-2], "000042.bin", "not a multiple of 16")


def test_bin_zero_points():
    assert_format_error(b"", "empty.bin", "zero points")


def test_bin_nan_inf_rows():
    records = np.concatenate([WITH_NAN, np.ones((6, 1), np.float32)], axis=1)
    assert_format_error(records.tobytes(), "scan.bin", *NAN_PROBLEM)


# --- .npy ----------------------------------------------------------------------------------


def test_npy_without_magic():
    assert_format_error(
        b"PK\x03\x04 a zip, not an array", "points.npy", "missing the \\x93NUMPY magic"
    )


def test_npy_pickled_object_array_is_refused():
    data = _npy(np.array([{"x": 1}, None], dtype=object), allow_pickle=True)
    assert_format_error(data, "points.npy", "unreadable .npy", "pickle")


def test_npy_truncated():
    assert_format_error(_npy(POINTS)[:-5], "points.npy", "truncated file", ".npy array data")


@pytest.mark.parametrize("shape", [(4, 2), (12,), (2, 3, 2)])
def test_npy_wrong_shape(shape):
    assert_format_error(
        _npy(np.zeros(shape, np.float32)), "points.npy", f"shape {shape}", "wrong number"
    )


def test_npy_non_numeric_dtype():
    assert_format_error(_npy(np.array([["a", "b", "c"]])), "points.npy", "not a real numeric type")


def test_npy_zero_points():
    assert_format_error(_npy(np.zeros((0, 3))), "points.npy", "zero points")


def test_npy_nan_inf_rows():
    assert_format_error(_npy(WITH_NAN.astype(np.float64)), "points.npy", *NAN_PROBLEM)


def test_npy_float64_beyond_float32_range_counts_as_inf():
    assert_format_error(
        _npy(np.array([[1e300, 0.0, 0.0]])), "points.npy", "1 of 1 rows have NaN/inf"
    )


# --- PCD -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("data", "problem"),
    [
        (_pcd(*XYZ_HEADER, "WIDTH 3", "POINTS 3"), "ends before a DATA line"),
        (_pcd("FIELDS x y z", "COLOR red", "DATA ascii"), "unknown keyword 'COLOR'"),
        (
            _pcd("FIELDS x y z", "SIZE 4 4", "TYPE F F F", "POINTS 1", "DATA ascii"),
            "SIZE has 2 values",
        ),
        (
            _pcd("FIELDS x y z", "SIZE 4 4 4", "TYPE F F F", "COUNT 1 1", "POINTS 1", "DATA ascii"),
            "COUNT has 2 values",
        ),
        (_pcd(*XYZ_HEADER, "WIDTH three", "DATA ascii"), "WIDTH has a non-integer value"),
        (
            _pcd("FIELDS x y z", "SIZE 4 4 3", "TYPE F F F", "POINTS 1", "DATA ascii"),
            "unsupported TYPE F with SIZE 3",
        ),
        (
            _pcd(*XYZ_HEADER, "WIDTH 4", "HEIGHT 2", "POINTS 6", "DATA ascii"),
            "WIDTH 4 x HEIGHT 2 != POINTS 6",
        ),
        (_pcd(*XYZ_HEADER, "HEIGHT 1", "DATA ascii"), "neither WIDTH nor POINTS"),
        (_pcd(*XYZ_HEADER, "POINTS 1", "DATA xml"), "DATA 'xml' is not one of"),
        (_pcd(*XYZ_HEADER, "POINTS 1", "POINTS 1", "DATA ascii"), "repeats POINTS"),
        (b"\x89PNG\r\n\x1a\n\x00\x00", "line 1 is not ASCII text"),
    ],
)
def test_pcd_bad_header(data, problem):
    assert_format_error(data, "cloud.pcd", "bad PCD header", problem)


def test_pcd_missing_z_field():
    data = _pcd(
        "FIELDS x y intensity",
        "SIZE 4 4 4",
        "TYPE F F F",
        "POINTS 1",
        "DATA ascii",
        body=b"1 2 3\n",
    )
    assert_format_error(data, "cloud.pcd", "lack z")


def test_pcd_ascii_row_with_wrong_field_count():
    assert_format_error(
        _pcd_xyz(3, "ascii", b"1 2 3\n4 5\n7 8 9\n"),
        "cloud.pcd",
        "wrong field count",
        "row 1 has 2 values",
    )


def test_pcd_ascii_truncated_rows():
    assert_format_error(
        _pcd_xyz(3, "ascii", b"1 2 3\n4 5 6\n"), "cloud.pcd", "truncated file", "2 rows"
    )


def test_pcd_ascii_non_numeric_value():
    assert_format_error(_pcd_xyz(1, "ascii", b"1 two 3\n"), "cloud.pcd", "non-numeric value")


def test_pcd_binary_truncated():
    assert_format_error(
        _pcd_xyz(3, "binary", POINTS.tobytes()[:-4]), "cloud.pcd", "truncated file", "32 bytes"
    )


def test_pcd_binary_wrong_byte_count():
    assert_format_error(
        _pcd_xyz(3, "binary", POINTS.tobytes() + b"\0" * 4), "cloud.pcd", "byte count mismatch"
    )


def test_pcd_binary_compressed_truncated_prefix():
    assert_format_error(
        _pcd_xyz(3, "binary_compressed", b"\x10\x00"), "cloud.pcd", "truncated file", "size prefix"
    )


def test_pcd_binary_compressed_truncated_payload():
    data = encode_points(POINTS, "pcd", data="binary_compressed")
    assert_format_error(data[:-3], "cloud.pcd", "truncated file", "binary_compressed payload")


def test_pcd_binary_compressed_wrong_uncompressed_size():
    body = np.array([4, 40], "<u4").tobytes() + b"\x02abc"
    assert_format_error(
        _pcd_xyz(3, "binary_compressed", body), "cloud.pcd", "uncompressed size is 40 bytes"
    )


def test_pcd_binary_compressed_corrupt_lzf():
    body = np.array([3, 36], "<u4").tobytes() + b"\x05ab"
    assert_format_error(_pcd_xyz(3, "binary_compressed", body), "cloud.pcd", "corrupt LZF data")


def test_pcd_zero_points():
    assert_format_error(_pcd_xyz(0, "binary", b""), "cloud.pcd", "zero points")


@pytest.mark.parametrize("mode", ["ascii", "binary", "binary_compressed"])
def test_pcd_nan_inf_rows(mode):
    nan_cloud = np.concatenate([WITH_NAN, POINTS])
    data = encode_points(
        np.nan_to_num(nan_cloud, nan=99.0, posinf=99.0, neginf=99.0), "pcd", data=mode
    )
    # Writers refuse NaN, so corrupt the encoded values: 99.0 is only ever a stand-in here.
    if mode == "ascii":
        data = data.replace(b"99 ", b"nan ").replace(b" 99\n", b" inf\n")
    elif mode == "binary":
        data = data.replace(np.float32(99).tobytes(), np.float32(np.nan).tobytes())
    else:
        data = data.replace(np.float32(99).tobytes(), np.float32(np.inf).tobytes())
    assert_format_error(data, "cloud.pcd", "3 of 9 rows have NaN/inf", "first bad row index 2")


# --- PLY -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("data", "problem"),
    [
        (b"PLY\nformat ascii 1.0\nend_header\n", "does not start with the 'ply' magic"),
        (_ply("format binary_middle_endian 1.0", *PLY_XYZ), "unknown format"),
        (_ply(*PLY_XYZ), "no 'format' line"),
        (
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n",
            "ends before 'end_header'",
        ),
        (
            _ply("format ascii 1.0", "element vertex 1", "property float128 x"),
            "unknown property type 'float128'",
        ),
        (_ply("format ascii 1.0", "property float x", *PLY_XYZ), "property before any element"),
        (_ply("format ascii 1.0", "element vertex many"), "not 'element <name> <count>'"),
        (
            _ply("format ascii 1.0", "element face 1", "property list float int v"),
            "non-integer list length",
        ),
        (
            _ply("format ascii 1.0", "element vertex 1", "property list uchar x"),
            "not a valid property line",
        ),
        (_ply("format ascii 1.0", "vertex 1"), "unknown keyword 'vertex'"),
    ],
)
def test_ply_bad_header(data, problem):
    assert_format_error(data, "mesh.ply", "bad PLY header", problem)


def test_ply_without_vertex_element():
    data = _ply(
        "format ascii 1.0",
        "element face 1",
        "property list uchar int vertex_indices",
        body=b"3 0 1 2\n",
    )
    assert_format_error(data, "mesh.ply", "no vertex element", "face")


def test_ply_vertex_without_z():
    data = _ply(
        "format ascii 1.0",
        "element vertex 1",
        "property float x",
        "property float y",
        body=b"1 2\n",
    )
    assert_format_error(data, "mesh.ply", "lacks scalar z")


def test_ply_zero_vertices():
    assert_format_error(
        _ply(
            "format ascii 1.0",
            "element vertex 0",
            "property float x",
            "property float y",
            "property float z",
        ),
        "mesh.ply",
        "zero points",
    )


def test_ply_ascii_wrong_field_count():
    data = _ply("format ascii 1.0", *PLY_XYZ, body=b"1 2 3\n4 5 6 7\n7 8 9\n")
    assert_format_error(data, "mesh.ply", "wrong field count", "vertex row 1 has 4 values")


def test_ply_ascii_list_vertex_wrong_field_count():
    data = _ply(
        "format ascii 1.0",
        "element vertex 1",
        "property list uchar float w",
        *PLY_XYZ[1:],
        "property float x",
        body=b"2 0.5 1 2 3\n",
    )
    assert_format_error(data, "mesh.ply", "wrong field count", "vertex row 0")


def test_ply_ascii_truncated():
    assert_format_error(
        _ply("format ascii 1.0", *PLY_XYZ, body=b"1 2 3\n"), "mesh.ply", "truncated file", "1 of 3"
    )


def test_ply_ascii_non_numeric():
    assert_format_error(
        _ply("format ascii 1.0", *PLY_XYZ, body=b"1 2 3\n4 x 6\n7 8 9\n"), "mesh.ply", "non-numeric"
    )


def test_ply_binary_truncated_vertices():
    data = _ply("format binary_little_endian 1.0", *PLY_XYZ, body=POINTS.tobytes()[:-1])
    assert_format_error(
        data, "mesh.ply", "truncated file", "element 'vertex'", "the data section has 35"
    )


def test_ply_binary_truncated_inside_faces_before_vertices():
    data = _ply(
        "format binary_little_endian 1.0",
        "element face 2",
        "property list uchar int vertex_indices",
        *PLY_XYZ,
        body=b"\x03" + np.arange(3, dtype="<i4").tobytes() + b"\x03\x00",
    )
    # Two faces and three vertices need at least 2 + 36 bytes: refused before the face walk.
    assert_format_error(data, "mesh.ply", "truncated file", "need at least 36 bytes")


def test_ply_binary_negative_list_length():
    data = _ply(
        "format binary_little_endian 1.0",
        "element face 1",
        "property list char int vertex_indices",
        *PLY_XYZ,
        body=b"\xff" + POINTS.tobytes(),
    )
    assert_format_error(data, "mesh.ply", "negative length -1")


@pytest.mark.parametrize("encoding", ["ascii", "binary_big_endian"])
def test_ply_nan_inf_rows(encoding):
    data = _ply(
        f"format {encoding} 1.0",
        "element vertex 6",
        *PLY_XYZ[1:],
        body=WITH_NAN.astype(">f4").tobytes()
        if encoding != "ascii"
        else "\n".join(" ".join(map(str, row)) for row in WITH_NAN.tolist()).encode(),
    )
    assert_format_error(data, "mesh.ply", *NAN_PROBLEM)


# --- LAS / LAZ -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("fmt", "cut", "problem"),
    [
        ("las", 50, ("unreadable LAS/LAZ data", "File is to small")),
        ("las", -7, ("truncated file: LAS file has 280 bytes", "3 points x 20-byte records")),
        ("laz", -40, ("unreadable LAS/LAZ data", "LazrsError")),
    ],
)
def test_las_truncated(fmt, cut, problem):
    data = encode_points(POINTS, fmt)
    assert_format_error(data[:cut], f"tile.{fmt}", *problem)


def test_las_garbage():
    assert_format_error(
        b"not a las file at all" * 20, "tile.las", "unreadable LAS/LAZ data", "signature"
    )


def test_las_without_laspy_is_an_import_error(monkeypatch):
    data = encode_points(POINTS, "las")
    monkeypatch.setitem(sys.modules, "laspy", None)
    with pytest.raises(ImportError, match=r"pip install 'ugp\[las\]'"):
        read_points(data, "las")


# --- sources and formats -------------------------------------------------------------------


def test_path_errors_name_the_path(tmp_path):
    path = tmp_path / "scan.bin"
    path.write_bytes(b"\0" * 17)
    with pytest.raises(PointCloudFormatError, match="scan.bin: size 17 bytes") as info:
        read_points(path)
    assert str(info.value).startswith(str(path))


def test_bytes_without_name_are_labelled_bytes():
    with pytest.raises(
        PointCloudFormatError, match=r"^<bytes>: size 5 bytes is not a multiple of 16"
    ):
        read_points(b"12345", "bin")


def test_bytes_without_format_or_name():
    with pytest.raises(
        PointCloudFormatError, match=r"^<bytes>: cannot tell the format.*expected format="
    ):
        read_points(b"ply\n")


@pytest.mark.parametrize("name", ["scan.xyz", "scan", "archive.npz"])
def test_unknown_extension(name, tmp_path):
    with pytest.raises(
        PointCloudFormatError, match=rf"{name}: unknown point-cloud file extension.*expected one of"
    ):
        read_points(tmp_path / name)
    with pytest.raises(PointCloudFormatError, match="unknown point-cloud file extension"):
        write_points(tmp_path / name, POINTS)


def test_unknown_format_argument():
    with pytest.raises(
        PointCloudFormatError, match=r"^scan.bin: unknown format 'e57'; expected one of bin"
    ):
        read_points(b"", "e57", name="scan.bin")


def test_missing_file_is_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_points(tmp_path / "missing.pcd")


# --- writer input --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("points", "problem"),
    [
        (np.zeros((4, 2)), r"shape \(N, 3\) or \(N, 4\), got \(4, 2\)"),
        (np.zeros((2, 3, 3)), r"got \(2, 3, 3\)"),
        (np.zeros((0, 3)), "zero rows"),
        (np.array([["a", "b", "c"]]), "real numeric dtype"),
        (np.array([[0, 0, 0], [np.nan, 1, 1]]), "1 rows with NaN/inf"),
        (np.array([[1e39, 0, 0]]), "NaN/inf"),
    ],
)
@pytest.mark.parametrize("fmt", ["bin", "npy", "pcd", "ply", "las"])
def test_writers_validate_points(fmt, points, problem):
    with pytest.raises(ValueError, match=problem):
        encode_points(points, fmt)


@pytest.mark.parametrize(
    ("fmt", "options", "error", "problem"),
    [
        ("pcd", {"data": "xml"}, ValueError, "PCD data mode"),
        ("ply", {"encoding": "utf8"}, ValueError, "PLY encoding"),
        ("las", {"scale": 0.0}, ValueError, "scale must be positive"),
        ("bin", {"data": "ascii"}, TypeError, "data"),
    ],
)
def test_writer_options_are_checked(fmt, options, error, problem):
    with pytest.raises(error, match=problem):
        encode_points(POINTS, fmt, **options)


def test_las_writer_rejects_unrepresentable_values():
    with pytest.raises(ValueError, match="intensity must lie in"):
        encode_points(np.array([[0, 0, 0, 70000.0]]), "las")
    with pytest.raises(ValueError, match="does not fit int32 steps"):
        encode_points(np.array([[0, 0, 0], [5e6, 0, 0]]), "las", scale=1e-3)
