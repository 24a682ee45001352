"""PLY point clouds and meshes: ascii, binary_little_endian and binary_big_endian.

Only the ``vertex`` element is decoded; other elements (faces, edges, ...) are skipped, and
vertex properties other than x, y, z (normals, colours, lists) are skipped by their layout.
"""

from __future__ import annotations

import struct

import numpy as np

from ugp_core.io.ascii_table import TextRows, parse_numbers, text_rows
from ugp_core.io.coordinates import finalize_xyz, writable_points
from ugp_core.io.errors import PointCloudFormatError
from ugp_core.io.limits import NO_LIMITS, ReadLimits, check_declared_points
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


def _min_record_bytes(element: PlyElement) -> int:
    """Bytes of the smallest binary record of ``element`` (every list empty)."""
    return sum(
        prop.dtype.itemsize if prop.count_dtype is None else prop.count_dtype.itemsize
        for prop in element.properties
    )


def _uniform_list_layout(
    data: bytes, position: int, element: PlyElement, byte_order: ByteOrder
) -> tuple[int, list[int]] | None:
    """(record size, byte offset of each property in a record) when every record's lists have
    the lengths of the first record's (triangle meshes, fixed-size lists), else None.

    Checked for all records at once with strided views of the list-length fields.
    """
    offsets, record, lengths = [], 0, []
    for prop in element.properties:
        offsets.append(record)
        if prop.count_dtype is None:
            record += prop.dtype.itemsize
            continue
        count_dtype = prop.count_dtype.newbyteorder(byte_order)
        if position + record + count_dtype.itemsize > len(data):
            return None
        length = int(np.frombuffer(data, count_dtype, count=1, offset=position + record)[0])
        if length < 0:
            return None
        lengths.append((record, count_dtype, length))
        record += count_dtype.itemsize + length * prop.dtype.itemsize
    if position + element.count * record > len(data):
        return None
    block = np.frombuffer(data, np.uint8, count=element.count * record, offset=position)
    rows = block.reshape(element.count, record)
    for at, count_dtype, length in lengths:
        field = np.ascontiguousarray(rows[:, at : at + count_dtype.itemsize]).view(count_dtype)
        if not np.all(field == length):
            return None
    return record, offsets


def _walk_list_records(
    data: bytes,
    position: int,
    element: PlyElement,
    byte_order: ByteOrder,
    source: str,
    limits: ReadLimits,
    wanted: tuple[str, ...] = (),
) -> tuple[int, dict[str, np.ndarray]]:
    """Step through binary records of an element that has list properties (variable size).

    Returns the offset after the element and, for each wanted scalar property, the
    (count,) int64 byte offsets of its value in every record. Fixed-length lists take a
    vectorised path; truly variable lists are walked record by record, for at most
    ``limits.max_points`` records.
    """
    wanted_at = {element.property_index(name): name for name in wanted}
    uniform = _uniform_list_layout(data, position, element, byte_order)
    if uniform is not None:
        record, property_offsets = uniform
        starts = position + np.arange(element.count, dtype=np.int64) * record
        return position + element.count * record, {
            name: starts + property_offsets[index] for index, name in wanted_at.items()
        }
    check_declared_points(
        element.count, limits, source, f"PLY element {element.name!r} with variable-length lists"
    )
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


def _check_binary_counts(data: bytes, header: PlyHeader, vertex_index: int, source: str) -> None:
    """Each element up to the vertex must fit the data section even with empty lists, so a
    declared count of 10^12 (or 10^26) is refused before any array of that size exists; the
    walk below then reports ordinary truncation record by record."""
    available = len(data) - header.data_offset
    for element in header.elements[: vertex_index + 1]:
        needed = element.count * _min_record_bytes(element)
        if needed > available:
            raise _truncated(
                source,
                element,
                f"{element.count} records need at least {needed} bytes, "
                f"the data section has {available}",
            )


def _decode_binary(
    data: bytes, header: PlyHeader, vertex_index: int, source: str, limits: ReadLimits
) -> np.ndarray:
    byte_order = BYTE_ORDERS[header.encoding]
    _check_binary_counts(data, header, vertex_index, source)
    position = header.data_offset
    for element in header.elements[:vertex_index]:
        if element.has_lists:
            position, _ = _walk_list_records(data, position, element, byte_order, source, limits)
        else:
            position += element.count * sum(prop.dtype.itemsize for prop in element.properties)
    vertex = header.elements[vertex_index]
    if vertex.has_lists:
        _, offsets = _walk_list_records(data, position, vertex, byte_order, source, limits, XYZ)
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


def _wrong_row(source: str, row: int, values: int, allowed: str) -> PointCloudFormatError:
    return PointCloudFormatError.build(
        source, f"wrong field count: PLY ascii vertex row {row} has {values} values", allowed
    )


def _list_row_columns(
    values: np.ndarray, rows: TextRows, vertex: PlyElement, source: str
) -> np.ndarray:
    """Index into ``values`` of x, y, z of every row of a vertex element with list properties:
    (R, 3) int64. Each property advances all rows at once; a list advances by its length."""
    ends = np.cumsum(rows.tokens)
    cursor = ends - rows.tokens
    picked: dict[str, np.ndarray] = {}
    allowed = "one value per property (lists: a non-negative integer length, then the items)"
    for prop in vertex.properties:
        if prop.count_dtype is None:
            picked.setdefault(prop.name, cursor.copy())
            cursor = cursor + 1
            continue
        inside = cursor < ends
        if not inside.all():
            row = int(np.flatnonzero(~inside)[0])
            raise _wrong_row(source, row, int(rows.tokens[row]), allowed)
        lengths = values[cursor]
        too_long = np.flatnonzero(lengths > ends - cursor - 1)
        bad = np.flatnonzero((lengths < 0) | (lengths != np.floor(lengths)))
        if too_long.size and not (bad.size and bad[0] <= too_long[0]):
            row = int(too_long[0])
            raise _wrong_row(source, row, int(rows.tokens[row]), allowed)
        if bad.size:
            row = int(bad[0])
            raise PointCloudFormatError.build(
                source,
                f"PLY ascii vertex row {row} gives list {prop.name!r} the length {lengths[row]:g}",
                allowed,
            )
        cursor = cursor + 1 + lengths.astype(np.int64)
    wrong = np.flatnonzero(cursor != ends)
    if wrong.size:
        row = int(wrong[0])
        raise _wrong_row(source, row, int(rows.tokens[row]), allowed)
    return np.stack([picked[name] for name in XYZ], axis=1)


def _decode_ascii(
    data: bytes, header: PlyHeader, vertex_index: int, source: str, limits: ReadLimits
) -> np.ndarray:
    block = data[header.data_offset :]
    if not block.isascii():
        raise PointCloudFormatError.build(
            source, "PLY ascii data contains non-ASCII bytes", "whitespace-separated numbers"
        )
    # One record per line, as every PLY writer emits; blank lines carry nothing.
    rows = text_rows(block)
    first = sum(element.count for element in header.elements[:vertex_index])
    vertex = header.elements[vertex_index]
    present = max(0, min(len(rows) - first, vertex.count))
    if present < vertex.count:
        raise _truncated(source, vertex, f"{present} of {vertex.count} vertex rows present")
    span = slice(first, first + vertex.count)
    vertex_rows = TextRows(rows.tokens[span], rows.starts[span], rows.ends[span])
    if not vertex.has_lists:
        per_row = len(vertex.properties)
        wrong = np.flatnonzero(vertex_rows.tokens != per_row)
        if wrong.size:
            row = int(wrong[0])
            raise _wrong_row(
                source,
                row,
                int(vertex_rows.tokens[row]),
                f"{per_row} values ({' '.join(prop.name for prop in vertex.properties)})",
            )
    section = block[int(vertex_rows.starts[0]) : int(vertex_rows.ends[-1])]
    values = parse_numbers(section, int(vertex_rows.tokens.sum()))
    if values is None:
        raise PointCloudFormatError.build(
            source, "PLY ascii vertex data has a non-numeric value", "numbers only"
        )
    if vertex.has_lists:
        return values[_list_row_columns(values, vertex_rows, vertex, source)]
    columns = [vertex.property_index(name) for name in XYZ]
    return values.reshape(vertex.count, len(vertex.properties))[:, columns]


def decode_ply(data: bytes, source: str, limits: ReadLimits = NO_LIMITS) -> np.ndarray:
    """Decode the vertex positions of a PLY file (x, y, z of any numeric type). -> (N, 3) float32.

    The vertex count is checked against ``limits`` and every declared element count against the
    bytes present before anything is decoded.
    """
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
    check_declared_points(vertex.count, limits, source, "PLY element vertex")
    if vertex.count == 0:
        return finalize_xyz(np.empty((0, 3), dtype=np.float32), source)
    decode = _decode_ascii if header.encoding == "ascii" else _decode_binary
    return finalize_xyz(decode(data, header, vertex_index, source, limits), source)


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
