"""The pipeline's refusal of a decoded cloud (wrong shape or dtype, NaN/inf, too few points, too
small an extent to form the superpoint level, or too many superpoints)."""

from __future__ import annotations

from ugp_core.io.errors import PointCloudError


class InvalidPointCloud(PointCloudError):
    """A point cloud the pipeline cannot register; `field` names the caller's argument."""
