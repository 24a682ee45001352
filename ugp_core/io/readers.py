"""``read_points``: one entry point for every supported point-cloud format."""

from __future__ import annotations

import os
from collections.abc import Callable

import numpy as np

from ugp_core.io.errors import PointCloudFormatError
from ugp_core.io.formats import SUPPORTED_FORMATS, format_from_name, normalize_format
from ugp_core.io.kitti_bin import decode_kitti_bin
from ugp_core.io.las import decode_las
from ugp_core.io.limits import NO_LIMITS, ReadLimits
from ugp_core.io.npy import decode_npy
from ugp_core.io.pcd import decode_pcd
from ugp_core.io.ply import decode_ply

BYTES_LABEL = "<bytes>"

_DECODERS: dict[str, Callable[[bytes, str, ReadLimits], np.ndarray]] = {
    "bin": decode_kitti_bin,
    "npy": decode_npy,
    "pcd": decode_pcd,
    "ply": decode_ply,
    "las": decode_las,
    "laz": decode_las,
}


def read_points(
    source: str | os.PathLike | bytes | bytearray | memoryview,
    format: str | None = None,
    *,
    name: str | None = None,
    limits: ReadLimits = NO_LIMITS,
) -> np.ndarray:
    """Read a point cloud's x, y, z as an ``(N, 3) float32`` array (N >= 1, all finite).

    source: a path, or the file's content as bytes.
    format: one of SUPPORTED_FORMATS (case-insensitive, leading dot allowed); default: from the
        extension of ``name`` or of the path. Bytes need ``format`` or a ``name`` with extension.
    name: the file name shown in error messages and used for format detection (default: the
        path, or "<bytes>").
    limits: most points (and decoded bytes) the file may declare; checked against its header
        before any allocation or decompression (DeclaredSizeError beyond).

    Raises FileNotFoundError (or another OSError) when the path cannot be opened, and
    PointCloudFormatError for any malformed content or an unknown format.
    """
    if isinstance(source, (bytes, bytearray, memoryview)):
        data = bytes(source)
        label = name if name is not None else BYTES_LABEL
        if format is None and name is None:
            raise PointCloudFormatError.build(
                label,
                "cannot tell the format of in-memory data",
                f"format= one of {', '.join(SUPPORTED_FORMATS)} or name= with a file extension",
            )
    else:
        path = os.fspath(source)
        label = name if name is not None else path
        data = None
    fmt = normalize_format(format, label) if format is not None else format_from_name(label)
    if data is None:
        with open(path, "rb") as file:
            data = file.read()
    return _DECODERS[fmt](data, label, limits)
