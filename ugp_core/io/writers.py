"""``write_points`` / ``encode_points``: serialise point clouds in every supported format."""

from __future__ import annotations

import functools
import os
from collections.abc import Callable

import numpy as np

from ugp_core.io.formats import format_from_name, normalize_format
from ugp_core.io.kitti_bin import encode_kitti_bin
from ugp_core.io.las import encode_las
from ugp_core.io.npy import encode_npy
from ugp_core.io.pcd import encode_pcd
from ugp_core.io.ply import encode_ply

_ENCODERS: dict[str, Callable[..., bytes]] = {
    "bin": encode_kitti_bin,
    "npy": encode_npy,
    "pcd": encode_pcd,
    "ply": encode_ply,
    "las": functools.partial(encode_las, compress=False),
    "laz": functools.partial(encode_las, compress=True),
}


def encode_points(points: np.ndarray, format: str, **options) -> bytes:
    """The file content for ``points`` in ``format``.

    points: (N, 3) float x, y, z, or (N, 4) with intensity as the 4th column; N >= 1, finite.
    Options per format:
      bin  none (intensity column written as zeros when points is (N, 3))
      npy  none (stored as float32 with the given shape)
      pcd  data="binary" | "ascii" | "binary_compressed"
      ply  encoding="binary_little_endian" | "ascii" | "binary_big_endian"
      las, laz  scale=1e-3 (metres per stored integer step)
    Raises ValueError for a bad array or option value, TypeError for an unknown option.
    """
    return _ENCODERS[normalize_format(format, "<output>")](points, **options)


def write_points(
    path: str | os.PathLike, points: np.ndarray, format: str | None = None, **options
) -> None:
    """Write ``points`` to ``path``; format from the argument or the path's extension.

    points: (N, 3) or (N, 4) as for ``encode_points``, which documents the options.
    """
    target = os.fspath(path)
    fmt = normalize_format(format, target) if format is not None else format_from_name(target)
    data = _ENCODERS[fmt](points, **options)
    with open(target, "wb") as file:
        file.write(data)
