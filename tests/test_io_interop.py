"""PCD and PLY files laid out the way other tools (PCL, Open3D, CloudCompare, meshing) write
them."""

from __future__ import annotations

import numpy as np
import pytest

from ugp_core.io import read_points
from ugp_core.io.lzf import lzf_compress

XYZ = np.array(
    [
        [1.5, -2.25, 3.0],
        [4.0, 5.5, -6.75],
        [0.125, 7.0, 8.5],
        [-9.0, 10.0, 11.25],
        [12.0, -13.5, 14.0],
        [15.75, 16.0, -17.0],
    ]
)


def _text(lines: list[str], newline: str = "\n") -> bytes:
    return (newline.join(lines) + newline).encode("ascii")


def _structured(names_formats: list[tuple[str, str]]) -> np.ndarray:
    """One packed record per XYZ row; x/y/z filled, other fields deterministic filler."""
    records = np.zeros(len(XYZ), dtype=np.dtype(names_formats))
    for name, _ in names_formats:
        if name in "xyz":
            records[name] = XYZ[:, "xyz".index(name)]
        else:
            records[name] = (np.arange(len(XYZ) * records[name][0].size) % 7 + 1).reshape(
                records[name].shape
            )
    return records


def test_pcd_ascii_other_field_order_extra_fields_and_count():
    header = [
        "# .PCD v0.7 - Point Cloud Data file format",
        "VERSION .7",
        "FIELDS intensity z rgb normal x _ y",
        "SIZE 4 4 4 4 8 1 4",
        "TYPE F F U F F U F",
        "COUNT 1 1 1 3 1 2 1",
        "WIDTH 3",
        "HEIGHT 2",
        "VIEWPOINT 0 0 0 1 0 0 0",
        "POINTS 6",
        "DATA ascii",
    ]
    rows = [f"0.5 {z} 4278190335 0.1 0.2 0.97 {x} 0 0 {y}" for x, y, z in XYZ]
    data = _text(header + rows, newline="\r\n")
    np.testing.assert_array_equal(read_points(data, name="organized.pcd"), XYZ.astype(np.float32))


def test_pcd_binary_mixed_types_other_order_and_padding_fields():
    # PCL pads with "_" fields; several may share the name. z as int16, x as float64.
    fields = [
        ("rgb", "<u4"),
        ("x", "<f8"),
        ("_", "<u1", (3,)),
        ("y", "<f4"),
        ("z", "<i2"),
        ("_b", "<u1"),
        ("intensity", "<f4"),
    ]
    xyz = XYZ.copy()
    xyz[:, 2] = np.round(xyz[:, 2])
    records = np.zeros(len(xyz), dtype=np.dtype([(f[0], *f[1:]) for f in fields]))
    records["x"], records["y"], records["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    records["rgb"] = 0xFF00FF
    records["_"] = 9
    header = [
        "FIELDS rgb x _ y z _ intensity",
        "SIZE 4 8 1 4 2 1 4",
        "TYPE U F U F I U F",
        "COUNT 1 1 3 1 1 1 1",
        "WIDTH 6",
        "HEIGHT 1",
        "POINTS 6",
        "DATA binary",
    ]
    data = _text(header) + records.tobytes()
    np.testing.assert_array_equal(read_points(data, "pcd"), xyz.astype(np.float32))


def test_pcd_binary_compressed_field_major_with_count_and_extras():
    names_formats = [
        ("normal", "<f4", (3,)),
        ("y", "<f4"),
        ("label", "<u2"),
        ("x", "<f8"),
        ("z", "<f4"),
    ]
    records = np.zeros(len(XYZ), dtype=np.dtype([(n, *rest) for n, *rest in names_formats]))
    records["x"], records["y"], records["z"] = XYZ[:, 0], XYZ[:, 1], XYZ[:, 2]
    records["normal"] = [0.0, 0.0, 1.0]
    records["label"] = 3
    # binary_compressed stores each field's values for all points together, in FIELDS order.
    raw = b"".join(np.ascontiguousarray(records[name]).tobytes() for name, *_ in names_formats)
    compressed = lzf_compress(raw)
    header = [
        "VERSION 0.7",
        "FIELDS normal y label x z",
        "SIZE 4 4 2 8 4",
        "TYPE F F U F F",
        "COUNT 3 1 1 1 1",
        "WIDTH 6",
        "HEIGHT 1",
        "POINTS 6",
        "DATA binary_compressed",
    ]
    data = _text(header) + np.array([len(compressed), len(raw)], "<u4").tobytes() + compressed
    np.testing.assert_array_equal(read_points(data, "pcd"), XYZ.astype(np.float32))


# Written by Open3D 0.20 (write_point_cloud(compressed=True)) for four coloured points:
# its LZF stream uses back-references, so this checks the decoder against liblzf's encoder.
OPEN3D_COMPRESSED_PCD = (
    b"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\n"
    b"TYPE F F F U\nCOUNT 1 1 1 1\nWIDTH 4\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 4\n"
    b"DATA binary_compressed\n0\x00\x00\x00@\x00\x00\x00\x08\x00\x00\xc0?\x00\x00\x80@\x00`\x07"
    b"@\x0b\x04\x10\xc0\x00\x00\xb0 \x0f@\x07@\x03\x00@ \x0b\x00\xd8 \x13@\x07@\x03\x00\xff\xc0"
    b"\x02\x04\x00\xff\xff\xff\x00"
)


def test_pcd_binary_compressed_written_by_open3d():
    expected = np.array(
        [[1.5, -2.25, 3.0], [4.0, 5.5, -6.75], [1.5, -2.25, 3.0], [1.5, -2.25, 3.0]], np.float32
    )
    np.testing.assert_array_equal(read_points(OPEN3D_COMPRESSED_PCD, name="open3d.pcd"), expected)


MESH_PROPERTIES = [
    ("x", "f8"),
    ("nx", "f4"),
    ("y", "f8"),
    ("z", "f8"),
    ("red", "u1"),
    ("quality", "i2"),
]
PLY_TYPE_NAMES = {"f8": "double", "f4": "float", "u1": "uchar", "i2": "short"}
FACES = [[0, 1, 2], [2, 3, 4, 5], [5, 0, 1]]


def _ply_header(encoding: str, faces_first: bool) -> list[str]:
    vertex = [f"element vertex {len(XYZ)}"] + [
        f"property {PLY_TYPE_NAMES[code]} {name}" for name, code in MESH_PROPERTIES
    ]
    face = [
        f"element face {len(FACES)}",
        "property list uchar int vertex_indices",
        "property uchar flags",
    ]
    body = face + vertex if faces_first else vertex + face
    return (
        ["ply", f"format {encoding} 1.0", "comment made by a mesher", "obj_info test"]
        + body
        + ["element edge 1", "property int vertex1", "property int vertex2", "end_header"]
    )


def _binary_mesh(byte_order: str, faces_first: bool) -> bytes:
    vertices = _structured([(name, byte_order + code) for name, code in MESH_PROPERTIES])
    faces = b"".join(
        np.array([len(face)], "u1").tobytes()
        + np.array(face, byte_order + "i4").tobytes()
        + b"\x01"
        for face in FACES
    )
    edge = np.array([0, 1], byte_order + "i4").tobytes()
    parts = [faces, vertices.tobytes()] if faces_first else [vertices.tobytes(), faces]
    return b"".join(parts) + edge


@pytest.mark.parametrize("faces_first", [False, True])
@pytest.mark.parametrize(
    ("encoding", "byte_order"), [("binary_little_endian", "<"), ("binary_big_endian", ">")]
)
def test_ply_binary_mesh_with_extra_properties_and_faces(encoding, byte_order, faces_first):
    data = _text(_ply_header(encoding, faces_first)) + _binary_mesh(byte_order, faces_first)
    np.testing.assert_array_equal(read_points(data, name="mesh.ply"), XYZ.astype(np.float32))


@pytest.mark.parametrize("faces_first", [False, True])
def test_ply_ascii_mesh_with_extra_properties_and_faces(faces_first):
    vertex_rows = [f"{x} 0.5 {y} {z} 200 -3" for x, y, z in XYZ]
    face_rows = [f"{len(face)} {' '.join(map(str, face))} 1" for face in FACES]
    rows = face_rows + vertex_rows if faces_first else vertex_rows + face_rows
    data = _text(_ply_header("ascii", faces_first) + rows + ["0 1"])
    np.testing.assert_array_equal(read_points(data, name="mesh.ply"), XYZ.astype(np.float32))


def test_ply_vertex_list_property_and_small_integer_coordinates():
    # x after a per-vertex list: offsets vary per record, so the reader must walk them.
    xyz = np.array([[1, 2, 3], [250, 0, 7], [9, 8, 255]], np.uint8)
    header = [
        "ply",
        "format binary_big_endian 1.0",
        "element vertex 3",
        "property uchar z",
        "property list ushort float weights",
        "property uchar x",
        "property short y",
        "end_header",
    ]
    body = b""
    for index, (x, y, z) in enumerate(xyz):
        weights = np.arange(index, dtype=">f4")
        body += bytes([z]) + np.array([index], ">u2").tobytes() + weights.tobytes()
        body += bytes([x]) + np.array([y], ">i2").tobytes()
    np.testing.assert_array_equal(read_points(_text(header) + body, "ply"), xyz.astype(np.float32))
    ascii_header = [
        "ply",
        "format ascii 1.0",
        "element vertex 3",
        "property uchar z",
        "property list uchar float weights",
        "property uchar x",
        "property short y",
        "end_header",
    ]
    rows = [f"{z} {i} {' '.join(['0.5'] * i)} {x} {y}" for i, (x, y, z) in enumerate(xyz)]
    np.testing.assert_array_equal(
        read_points(_text(ascii_header + rows), "ply"), xyz.astype(np.float32)
    )
