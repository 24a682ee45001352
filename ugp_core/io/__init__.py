"""Point-cloud readers and writers: KITTI .bin, .npy, PCD, PLY, LAS/LAZ (optional laspy).

Every reader returns ``(N, 3) float32``; every malformed input raises PointCloudFormatError.
"""

from ugp_core.io.errors import PointCloudError, PointCloudFormatError
from ugp_core.io.formats import SUPPORTED_FORMATS, format_from_name
from ugp_core.io.limits import DeclaredSizeError, ReadLimits
from ugp_core.io.readers import read_points
from ugp_core.io.writers import encode_points, write_points

__all__ = [
    "SUPPORTED_FORMATS",
    "PointCloudError",
    "DeclaredSizeError",
    "ReadLimits",
    "PointCloudFormatError",
    "encode_points",
    "format_from_name",
    "read_points",
    "write_points",
]
