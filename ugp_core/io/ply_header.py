"""Parsing of the PLY text header: format line, elements and their (list) properties."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ugp_core.io.errors import PointCloudFormatError
from ugp_core.io.header_lines import ascii_header_lines

ENCODINGS = ("ascii", "binary_little_endian", "binary_big_endian")
ByteOrder = Literal["<", ">"]  # numpy / struct byte-order characters
BYTE_ORDERS: dict[str, ByteOrder] = {"binary_little_endian": "<", "binary_big_endian": ">"}
# PLY type names, both the original and the sized spellings.
SCALAR_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}
_EXPECTED_HEADER = (
    "a PLY header: 'ply', 'format <ascii|binary_little_endian|binary_big_endian> 1.0', "
    "'element'/'property' lines, 'end_header'"
)
_END_HEADER = "end_header"


@dataclass(frozen=True)
class PlyProperty:
    """One property; ``count_dtype`` is the list-length type of a list property, else None."""

    name: str
    dtype: np.dtype  # native byte order; the file's order is applied when decoding
    count_dtype: np.dtype | None = None


@dataclass(frozen=True)
class PlyElement:
    name: str
    count: int
    properties: tuple[PlyProperty, ...]

    @property
    def has_lists(self) -> bool:
        return any(prop.count_dtype is not None for prop in self.properties)

    def property_index(self, name: str) -> int:
        """Index of the first property called `name`; KeyError if there is none (the readers
        check that x, y and z exist before they ask)."""
        for index, prop in enumerate(self.properties):
            if prop.name == name:
                return index
        raise KeyError(f"element {self.name!r} has no property {name!r}")


@dataclass(frozen=True)
class PlyHeader:
    encoding: str  # one of ENCODINGS
    elements: tuple[PlyElement, ...]
    data_offset: int  # byte offset of the first byte after the end_header line


def _bad_header(source: str, problem: str) -> PointCloudFormatError:
    return PointCloudFormatError.build(source, f"bad PLY header: {problem}", _EXPECTED_HEADER)


def _scalar_type(source: str, line_number: int, name: str) -> np.dtype:
    if name not in SCALAR_TYPES:
        raise _bad_header(source, f"line {line_number} uses unknown property type {name!r}")
    return np.dtype(SCALAR_TYPES[name])


def _header_lines(data: bytes, source: str) -> tuple[list[tuple[int, str]], int]:
    """(line number, text) of the lines between the magic line and end_header; data offset."""
    lines: list[tuple[int, str]] = []
    for line_number, line, offset in ascii_header_lines(
        data, lambda problem: _bad_header(source, problem)
    ):
        if line == _END_HEADER:
            return lines[1:], offset
        lines.append((line_number, line))
    raise _bad_header(source, "the header ends before 'end_header' (truncated or not a PLY file)")


def _parse_property(source: str, line_number: int, line: str, tokens: list[str]) -> PlyProperty:
    """'property <type> <name>' or 'property list <count type> <item type> <name>'."""
    if len(tokens) == 2:
        return PlyProperty(tokens[1], _scalar_type(source, line_number, tokens[0]))
    if len(tokens) == 4 and tokens[0] == "list":
        count_dtype = _scalar_type(source, line_number, tokens[1])
        if count_dtype.kind not in "iu":
            raise _bad_header(source, f"line {line_number} has a non-integer list length type")
        return PlyProperty(tokens[3], _scalar_type(source, line_number, tokens[2]), count_dtype)
    raise _bad_header(source, f"line {line_number} is not a valid property line: {line!r}")


def parse_ply_header(data: bytes, source: str) -> PlyHeader:
    """Parse and validate the header at the start of ``data``; raise PointCloudFormatError."""
    if not (data.startswith(b"ply\n") or data.startswith(b"ply\r\n")):
        raise _bad_header(source, "the file does not start with the 'ply' magic line")
    encoding = None
    elements: list[tuple[str, int, list[PlyProperty]]] = []
    lines, data_offset = _header_lines(data, source)
    for line_number, line in lines:
        keyword, *tokens = line.split() or [""]
        if keyword in ("comment", "obj_info", ""):
            continue
        if keyword == "format":
            if len(tokens) != 2 or tokens[0] not in ENCODINGS:
                raise _bad_header(source, f"line {line_number} has an unknown format {line!r}")
            encoding = tokens[0]
        elif keyword == "element":
            if len(tokens) != 2 or not tokens[1].isdigit():
                raise _bad_header(
                    source, f"line {line_number} is not 'element <name> <count>': {line!r}"
                )
            elements.append((tokens[0], int(tokens[1]), []))
        elif keyword == "property":
            if not elements:
                raise _bad_header(
                    source, f"line {line_number} declares a property before any element"
                )
            elements[-1][2].append(_parse_property(source, line_number, line, tokens))
        else:
            raise _bad_header(source, f"line {line_number} starts with unknown keyword {keyword!r}")
    if encoding is None:
        raise _bad_header(source, "no 'format' line")
    return PlyHeader(
        encoding,
        tuple(PlyElement(name, count, tuple(props)) for name, count, props in elements),
        data_offset,
    )
