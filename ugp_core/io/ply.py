"""PLY point clouds and meshes: ascii, binary_little_endian and binary_big_endian.

Only the ``vertex`` element is decoded; other elements (faces, edges, ...) are skipped, and
vertex properties other than x, y, z (normals, colours, lists) are skipped by their layout.
"""

from __future__ import annotations

import itertools
import struct

import numpy as np

from ugp_core.io.coordinates import finalize_xyz, writable_points
from ugp_core.io.errors import PointCloudFormatError
from ugp_core.io.ply_header import (
    BYTE_ORDERS,
    ENCODINGS,
    ByteOrder,
    PlyElement,
    PlyHeader,
    parse_ply_header,
)

XYZ = ("x", "y", "z")
_STRUCT_CODES = {"i1": "b", "u1": "B", "i2": "h", "u2": "H", "i4": "i", "u4": "I"}
_WRITTEN_PROPERTIES = ("x", "y", "z", "intensity")
# 9 significant digits round-trip every float32 exactly.
_ASCII_FLOAT_FORMAT = "%.9g"


def _truncated(source: str, element: PlyElement, detail: str) -> PointCloudFormatError:
    return PointCloudFormatError.build(
        source,
        f"truncated file: PLY data ends inside element {element.name!r} ({detail})",
        f"{element.count} complete {element.name} records",
    )


def _walk_list_records(
    data: bytes,
    position: int,
    element: PlyElement,
    byte_order: ByteOrder,
    source: str,
    wanted: tuple[str, ...] = (),
) -> tuple[int, dict[str, np.ndarray]]:
    """Step through binary records of an element that has list properties (variable size).

    Returns the offset after the element and, for each wanted scalar property, the
    (count,) int64 byte offsets of its value in every record.
    """
    wanted_at = {element.property_index(name): name for name in wanted}
    offsets = {name: np.empty(element.count, dtype=np.int64) for name in wanted}
    length_structs = {
        index: struct.Struct(byte_order + _STRUCT_CODES[prop.count_dtype.str[1:]])
        for index, prop in enumerate(element.properties)
        if prop.count_dtype is not None
    }
    for record in range(element.count):
        for index, prop in enumerate(element.properties):
            if index in wanted_at:
                offsets[wanted_at[index]][record] = position
            if prop.count_dtype is None:
                position += prop.dtype.itemsize
                continue
            try:
                (length,) = length_structs[index].unpack_from(data, position)
            except struct.error:
                raise _truncated(source, element, f"record {record}") from None
            if length < 0:
                raise PointCloudFormatError.build(
                    source,
                    f"PLY list {prop.name!r} of {element.name} record {record} has "
                    f"negative length {length}",
                    "non-negative list lengths",
                )
            position += length_structs[index].size + length * prop.dtype.itemsize
    if position > len(data):
        raise _truncated(source, element, f"needs {position} bytes, file has {len(data)}")
    return position, offsets


def _fixed_record_dtype(
    element: PlyElement, byte_order: ByteOrder, names: tuple[str, ...]
) -> np.dtype:
    """Structured dtype reading ``names`` out of fixed-size records of ``element``."""
    offsets: dict[str, tuple[np.dtype, int]] = {}
    position = 0
    for prop in element.properties:
        offsets.setdefault(prop.name, (prop.dtype.newbyteorder(byte_order), position))
        position += prop.dtype.itemsize
    return np.dtype(
        {
            "names": list(names),
            "formats": [offsets[name][0] for name in names],
            "offsets": [offsets[name][1] for name in names],
            "itemsize": position,
        }
    )


def _decode_binary(data: bytes, header: PlyHeader, vertex_index: int, source: str) -> np.ndarray:
    byte_order = BYTE_ORDERS[header.encoding]
    position = header.data_offset
    for element in header.elements[:vertex_index]:
        if element.has_lists:
            position, _ = _walk_list_records(data, position, element, byte_order, source)
        else:
            position += element.count * sum(prop.dtype.itemsize for prop in element.properties)
            if position > len(data):
                raise _truncated(source, element, f"needs {position} bytes, file has {len(data)}")
    vertex = header.elements[vertex_index]
    if vertex.has_lists:
        _, offsets = _walk_list_records(data, position, vertex, byte_order, source, XYZ)
        buffer = np.frombuffer(data, dtype=np.uint8)
        columns = []
        for name in XYZ:
            dtype = vertex.properties[vertex.property_index(name)].dtype.newbyteorder(byte_order)
            byte_index = offsets[name][:, None] + np.arange(dtype.itemsize)
            columns.append(buffer[byte_index].view(dtype).reshape(-1))
        return np.stack(columns, axis=1)
    record_dtype = _fixed_record_dtype(vertex, byte_order, XYZ)
    needed = vertex.count * record_dtype.itemsize
    if len(data) - position < needed:
        raise _truncated(
            source,
            vertex,
            f"{len(data) - position} bytes left, {vertex.count} vertices x "
            f"{record_dtype.itemsize} bytes = {needed} needed",
        )
    records = np.frombuffer(data, dtype=record_dtype, count=vertex.count, offset=position)
    return np.stack([records[name] for name in XYZ], axis=1)


def _row_xyz_tokens(row: list[str], vertex: PlyElement, row_index: int, source: str) -> list[str]:
    """x, y, z tokens of one ascii vertex row whose properties include lists."""
    picked: dict[str, str] = {}
    position = 0
    try:
        for prop in vertex.properties:
            if prop.count_dtype is None:
                picked.setdefault(prop.name, row[position])
                position += 1
            else:
                position += 1 + int(row[position])
    except (IndexError, ValueError):
        position = -1
    if position != len(row):
        raise PointCloudFormatError.build(
            source,
            f"wrong field count: PLY ascii vertex row {row_index} has {len(row)} values "
            "that do not match its properties",
            "one value per property (lists: length then items)",
        )
    return [picked[name] for name in XYZ]


def _decode_ascii(data: bytes, header: PlyHeader, vertex_index: int, source: str) -> np.ndarray:
    try:
        text = data[header.data_offset :].decode("ascii")
    except UnicodeDecodeError:
        raise PointCloudFormatError.build(
            source, "PLY ascii data contains non-ASCII bytes", "whitespace-separated numbers"
        ) from None
    # One record per line, as every PLY writer emits; blank lines carry nothing.
    rows = [row for row in (line.split() for line in text.splitlines()) if row]
    first = sum(element.count for element in header.elements[:vertex_index])
    vertex = header.elements[vertex_index]
    vertex_rows = rows[first : first + vertex.count]
    if len(vertex_rows) < vertex.count:
        raise _truncated(
            source, vertex, f"{len(vertex_rows)} of {vertex.count} vertex rows present"
        )
    if vertex.has_lists:
        tokens = [_row_xyz_tokens(row, vertex, i, source) for i, row in enumerate(vertex_rows)]
        columns = [0, 1, 2]
        per_row = 3
    else:
        per_row = len(vertex.properties)
        for index, row in enumerate(vertex_rows):
            if len(row) != per_row:
                raise PointCloudFormatError.build(
                    source,
                    f"wrong field count: PLY ascii vertex row {index} has {len(row)} values",
                    f"{per_row} values ({' '.join(prop.name for prop in vertex.properties)})",
                )
        tokens = vertex_rows
        columns = [vertex.property_index(name) for name in XYZ]
    try:
        values = np.array(list(itertools.chain.from_iterable(tokens)), dtype=np.float64)
    except ValueError as error:
        raise PointCloudFormatError.build(
            source, f"PLY ascii vertex data has a non-numeric value ({error})", "numbers only"
        ) from None
    return values.reshape(vertex.count, per_row)[:, columns]


def decode_ply(data: bytes, source: str) -> np.ndarray:
    """Decode the vertex positions of a PLY file (x, y, z of any numeric type). -> (N, 3)
    float32."""
    header = parse_ply_header(data, source)
    names = [element.name for element in header.elements]
    if "vertex" not in names:
        raise PointCloudFormatError.build(
            source,
            f"PLY file has no vertex element (elements: {', '.join(names) or 'none'})",
            "an 'element vertex <count>' with x, y, z properties",
        )
    vertex_index = names.index("vertex")
    vertex = header.elements[vertex_index]
    scalar_names = {prop.name for prop in vertex.properties if prop.count_dtype is None}
    missing = [name for name in XYZ if name not in scalar_names]
    if missing:
        raise PointCloudFormatError.build(
            source,
            f"PLY vertex element lacks scalar {', '.join(missing)} properties",
            "vertex properties x, y and z",
        )
    if vertex.count == 0:
        return finalize_xyz(np.empty((0, 3), dtype=np.float32), source)
    decode = _decode_ascii if header.encoding == "ascii" else _decode_binary
    return finalize_xyz(decode(data, header, vertex_index, source), source)


def encode_ply(points: np.ndarray, encoding: str = "binary_little_endian") -> bytes:
    """Encode points (N, 3) or (N, 4 with intensity) as float vertex properties x y z [intensity].

    encoding: "ascii", "binary_little_endian" or "binary_big_endian".
    """
    if encoding not in ENCODINGS:
        raise ValueError(f"PLY encoding must be one of {', '.join(ENCODINGS)}, got {encoding!r}")
    values = writable_points(points)
    properties = "".join(
        f"property float {name}\n" for name in _WRITTEN_PROPERTIES[: values.shape[1]]
    )
    header = (
        f"ply\nformat {encoding} 1.0\ncomment written by ugp_core.io\n"
        f"element vertex {values.shape[0]}\n{properties}end_header\n"
    ).encode("ascii")
    if encoding == "ascii":
        lines = "\n".join(
            " ".join(_ASCII_FLOAT_FORMAT % value for value in row) for row in values.tolist()
        )
        return header + lines.encode("ascii") + b"\n"
    return header + values.astype(BYTE_ORDERS[encoding] + "f4").tobytes()
