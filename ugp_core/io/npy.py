"""NumPy ``.npy`` arrays of shape (N, 3) or (N, >=3); pickled/object arrays are refused.

The header (magic, version, dtype, shape) is read on its own and checked against the limits and
the bytes actually present before the data is viewed in place: a 176-byte file declaring
10^12 rows is refused without allocating anything.
"""

from __future__ import annotations

import io
import math

import numpy as np

from ugp_core.io.coordinates import finalize_xyz, writable_points
from ugp_core.io.errors import PointCloudFormatError
from ugp_core.io.limits import NO_LIMITS, ReadLimits, check_declared_points, truncated

_MAGIC = b"\x93NUMPY"
_NUMERIC_KINDS = "iuf"
_HEADER_READERS = {
    (1, 0): np.lib.format.read_array_header_1_0,
    (2, 0): np.lib.format.read_array_header_2_0,
}


def _read_header(data: bytes, source: str) -> tuple[tuple[int, ...], bool, np.dtype, int]:
    """(shape, fortran_order, dtype, data offset) from the .npy header."""
    stream = io.BytesIO(data)
    try:
        version = np.lib.format.read_magic(stream)
        if version not in _HEADER_READERS:
            raise ValueError(f"unsupported .npy version {version[0]}.{version[1]}")
        shape, fortran_order, dtype = _HEADER_READERS[version](stream)
    except (ValueError, EOFError, OSError, SyntaxError, TypeError) as error:
        raise PointCloudFormatError.build(
            source, f"unreadable .npy header ({error})", "a complete, non-pickled .npy array"
        ) from error
    return shape, fortran_order, dtype, stream.tell()


def decode_npy(data: bytes, source: str, limits: ReadLimits = NO_LIMITS) -> np.ndarray:
    """Decode an .npy file. Columns 0..2 are x, y, z; extra columns are ignored.

    -> (N, 3) float32. The shape is checked against ``limits`` and the bytes present first.
    """
    # np.load would silently accept .npz archives and try pickles; the header reader does neither.
    if not data.startswith(_MAGIC):
        raise PointCloudFormatError.build(
            source, "not an .npy file (missing the \\x93NUMPY magic)", "a NumPy .npy array file"
        )
    shape, fortran_order, dtype, offset = _read_header(data, source)
    if dtype.hasobject:
        raise PointCloudFormatError.build(
            source,
            "unreadable .npy array (an object array needs pickle, which is refused)",
            "a complete, non-pickled .npy array",
        )
    if dtype.kind not in _NUMERIC_KINDS or dtype.fields is not None:
        raise PointCloudFormatError.build(
            source, f"array dtype {dtype} is not a real numeric type", "an integer or float array"
        )
    if len(shape) != 2 or shape[1] < 3:
        raise PointCloudFormatError.build(
            source,
            f"array shape {shape} has the wrong number of columns or dimensions",
            "shape (N, 3) or (N, >=3) with x, y, z in the first three columns",
        )
    check_declared_points(shape[0], limits, source, ".npy shape")
    needed = math.prod(shape) * dtype.itemsize
    available = len(data) - offset
    if available != needed:
        problem = truncated(
            source, ".npy array data", available, needed, f"shape {shape} of {dtype}"
        )
        if available > needed:
            problem = PointCloudFormatError.build(
                source,
                f"byte count mismatch: .npy array data has {available} bytes",
                f"{needed} bytes (shape {shape} of {dtype})",
            )
        raise problem
    flat = np.frombuffer(data, dtype=dtype, count=math.prod(shape), offset=offset)
    array = flat.reshape(shape, order="F" if fortran_order else "C")
    return finalize_xyz(array[:, :3], source)


def encode_npy(points: np.ndarray) -> bytes:
    """Encode points (N, 3) or (N, 4) as a float32 .npy array of the same shape."""
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, writable_points(points), allow_pickle=False)
    return buffer.getvalue()
