"""NumPy ``.npy`` arrays of shape (N, 3) or (N, >=3); pickled/object arrays are refused."""

from __future__ import annotations

import io

import numpy as np

from ugp_core.io.coordinates import finalize_xyz, writable_points
from ugp_core.io.errors import PointCloudFormatError

_MAGIC = b"\x93NUMPY"
_NUMERIC_KINDS = "iuf"


def decode_npy(data: bytes, source: str) -> np.ndarray:
    """Decode an .npy file. Columns 0..2 are x, y, z; extra columns are ignored. -> (N, 3)
    float32."""
    # np.load would silently accept .npz archives and try pickles; read_array does neither.
    if not data.startswith(_MAGIC):
        raise PointCloudFormatError.build(
            source, "not an .npy file (missing the \\x93NUMPY magic)", "a NumPy .npy array file"
        )
    try:
        array = np.lib.format.read_array(io.BytesIO(data), allow_pickle=False)
    except (ValueError, EOFError, OSError, SyntaxError, TypeError) as error:
        raise PointCloudFormatError.build(
            source, f"unreadable .npy array ({error})", "a complete, non-pickled .npy array"
        ) from error
    if array.dtype.kind not in _NUMERIC_KINDS or array.dtype.fields is not None:
        raise PointCloudFormatError.build(
            source,
            f"array dtype {array.dtype} is not a real numeric type",
            "an integer or float array",
        )
    if array.ndim != 2 or array.shape[1] < 3:
        raise PointCloudFormatError.build(
            source,
            f"array shape {array.shape} has the wrong number of columns or dimensions",
            "shape (N, 3) or (N, >=3) with x, y, z in the first three columns",
        )
    return finalize_xyz(array[:, :3], source)


def encode_npy(points: np.ndarray) -> bytes:
    """Encode points (N, 3) or (N, 4) as a float32 .npy array of the same shape."""
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, writable_points(points), allow_pickle=False)
    return buffer.getvalue()
