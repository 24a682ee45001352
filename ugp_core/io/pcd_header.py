"""Parsing of the PCD v0.7 text header (FIELDS/SIZE/TYPE/COUNT/WIDTH/HEIGHT/POINTS/DATA)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ugp_core.io.errors import PointCloudFormatError
from ugp_core.io.header_lines import ascii_header_lines

KEYWORDS = (
    "VERSION",
    "FIELDS",
    "SIZE",
    "TYPE",
    "COUNT",
    "WIDTH",
    "HEIGHT",
    "VIEWPOINT",
    "POINTS",
    "DATA",
)
DATA_MODES = ("ascii", "binary", "binary_compressed")
# (TYPE, SIZE) pairs of the PCD spec; PCD binary data is little-endian in practice (x86 writers).
_FIELD_DTYPES = {
    ("I", 1): "<i1",
    ("I", 2): "<i2",
    ("I", 4): "<i4",
    ("I", 8): "<i8",
    ("U", 1): "<u1",
    ("U", 2): "<u2",
    ("U", 4): "<u4",
    ("U", 8): "<u8",
    ("F", 4): "<f4",
    ("F", 8): "<f8",
}
_EXPECTED_HEADER = (
    "a PCD v0.7 header (FIELDS, SIZE, TYPE, [COUNT], WIDTH, HEIGHT, POINTS, DATA lines)"
)
XYZ = ("x", "y", "z")


@dataclass(frozen=True)
class PcdHeader:
    """Decoded header. All tuples have one entry per field, in file order."""

    fields: tuple[str, ...]
    dtypes: tuple[np.dtype, ...]
    counts: tuple[int, ...]
    width: int
    height: int
    points: int
    data: str  # one of DATA_MODES
    data_offset: int  # byte offset of the first byte after the DATA line

    @property
    def record_size(self) -> int:
        """Bytes per point in binary layouts."""
        return sum(
            dtype.itemsize * count for dtype, count in zip(self.dtypes, self.counts, strict=True)
        )

    @property
    def values_per_point(self) -> int:
        """Numbers per point (one per field element) in the ascii layout."""
        return sum(self.counts)

    def byte_offset(self, field_index: int) -> int:
        """Bytes before the field inside one binary record."""
        return sum(self.dtypes[i].itemsize * self.counts[i] for i in range(field_index))

    def value_offset(self, field_index: int) -> int:
        """Numbers before the field inside one ascii row."""
        return sum(self.counts[:field_index])

    def xyz_indices(self) -> tuple[int, int, int]:
        """Index of the first field named x, y and z (duplicate names such as '_' are legal)."""
        x, y, z = (self.fields.index(name) for name in XYZ)
        return x, y, z


def _bad_header(source: str, problem: str) -> PointCloudFormatError:
    return PointCloudFormatError.build(source, f"bad PCD header: {problem}", _EXPECTED_HEADER)


def _read_header_lines(data: bytes, source: str) -> tuple[dict[str, list[str]], int]:
    """Keyword -> tokens for each header line up to and including DATA; offset after DATA."""
    entries: dict[str, list[str]] = {}
    for line_number, line, offset in ascii_header_lines(
        data, lambda problem: _bad_header(source, problem)
    ):
        if not line or line.startswith("#"):
            continue
        keyword, *tokens = line.split()
        if keyword not in KEYWORDS:
            raise _bad_header(source, f"line {line_number} starts with unknown keyword {keyword!r}")
        if keyword in entries:
            raise _bad_header(source, f"line {line_number} repeats {keyword}")
        entries[keyword] = tokens
        if keyword == "DATA":
            return entries, offset
    raise _bad_header(source, "the header ends before a DATA line (truncated or not a PCD file)")


def _non_negative_ints(source: str, keyword: str, tokens: list[str]) -> list[int]:
    try:
        values = [int(token) for token in tokens]
    except ValueError:
        raise _bad_header(
            source, f"{keyword} has a non-integer value in {' '.join(tokens)!r}"
        ) from None
    if any(value < 0 for value in values):
        raise _bad_header(source, f"{keyword} has a negative value in {' '.join(tokens)!r}")
    return values


def _single_int(source: str, entries: dict[str, list[str]], keyword: str) -> int | None:
    if keyword not in entries:
        return None
    values = _non_negative_ints(source, keyword, entries[keyword])
    if len(values) != 1:
        raise _bad_header(source, f"{keyword} needs exactly one value, got {len(values)}")
    return values[0]


def parse_pcd_header(data: bytes, source: str) -> PcdHeader:
    """Parse and validate the header at the start of ``data``; raise PointCloudFormatError."""
    entries, data_offset = _read_header_lines(data, source)
    for keyword in ("FIELDS", "SIZE", "TYPE"):
        if keyword not in entries:
            raise _bad_header(source, f"missing the {keyword} line")
    fields = tuple(entries["FIELDS"])
    sizes = _non_negative_ints(source, "SIZE", entries["SIZE"])
    types = [token.upper() for token in entries["TYPE"]]
    counts = _non_negative_ints(source, "COUNT", entries.get("COUNT", ["1"] * len(fields)))
    for keyword, values in (("SIZE", sizes), ("TYPE", types), ("COUNT", counts)):
        if len(values) != len(fields):
            raise _bad_header(
                source, f"FIELDS lists {len(fields)} fields but {keyword} has {len(values)} values"
            )
    dtypes = []
    for name, kind, size in zip(fields, types, sizes, strict=True):
        if (kind, size) not in _FIELD_DTYPES:
            raise _bad_header(
                source, f"field {name!r} has unsupported TYPE {kind} with SIZE {size}"
            )
        dtypes.append(np.dtype(_FIELD_DTYPES[(kind, size)]))
    missing = [name for name in XYZ if name not in fields]
    if missing:
        raise PointCloudFormatError.build(
            source,
            f"PCD FIELDS {' '.join(fields)!r} lack {', '.join(missing)}",
            "fields x, y and z",
        )
    if any(counts[fields.index(name)] == 0 for name in XYZ):
        raise _bad_header(source, "x, y or z has COUNT 0")

    width = _single_int(source, entries, "WIDTH")
    height = _single_int(source, entries, "HEIGHT")
    points = _single_int(source, entries, "POINTS")
    height = 1 if height is None else height
    if points is None:
        if width is None:
            raise _bad_header(source, "neither WIDTH nor POINTS is given")
        points = width * height
    if width is None:
        width = points // max(height, 1)
    if width * height != points:
        raise _bad_header(source, f"WIDTH {width} x HEIGHT {height} != POINTS {points}")

    mode_tokens = entries["DATA"]
    mode = mode_tokens[0].lower() if len(mode_tokens) == 1 else " ".join(mode_tokens)
    if mode not in DATA_MODES:
        raise _bad_header(source, f"DATA {mode!r} is not one of {', '.join(DATA_MODES)}")
    return PcdHeader(fields, tuple(dtypes), tuple(counts), width, height, points, mode, data_offset)
