"""What a preprocessed cloud may be before the encoder runs on it, with errors that say why not.

Three bounds, all checked on the CloudInputs (after voxelisation, before any encoder memory is
taken): enough superpoints for the attention's triplet angles, at most `max_superpoints` (the
encoder's memory grows with their square), and optionally an encoder memory estimate
(ugp_core.pipeline.onnx_encoder.encoder_memory_estimate) within `max_encoder_memory_bytes`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ugp_core.pipeline.errors import InvalidPointCloud
from ugp_core.pipeline.onnx_encoder import (
    ENCODER_BASE_BYTES,
    ENCODER_BYTES_PER_SUPERPOINT_PAIR,
    encoder_memory_estimate,
    widest_stage_neighbors,
)
from ugp_core.preprocess import CloudInputs

# The attention's geometric embedding holds M x M x d floats per layer: the encoder's memory grows
# with the square of the superpoint count M. Measured with the compact model (one thread): a
# 512-superpoint cloud peaks at +0.33 GB, 1000 at +1.2 GB; LiDAR scans form 150-600 (simulated
# 64/128-beam and real OS1-64 scans). Beyond this bound a cloud is refused before the encoder.
MAX_SUPERPOINTS = 1024
MIB = 1024 * 1024


@dataclass(frozen=True)
class EncoderLimits:
    """min_superpoints / max_superpoints: bounds on the superpoint count M; max_memory_bytes:
    bound on the encoder memory estimate (None: none); coarse_voxel, fine_voxel: the pyramid's
    last and first voxel sizes (m), named in the errors."""

    min_superpoints: int
    max_superpoints: int
    max_memory_bytes: int | None
    coarse_voxel: float
    fine_voxel: float

    def __post_init__(self) -> None:
        if self.max_superpoints < 1:
            raise ValueError(f"max_superpoints must be >= 1, got {self.max_superpoints}")

    def max_encodable_superpoints(self) -> int:
        """Most superpoints a cloud may form under both superpoint bounds (the memory bound's
        share of superpoints, as if the cloud's pyramid stages cost nothing)."""
        if self.max_memory_bytes is None:
            return self.max_superpoints
        spare = max(0, self.max_memory_bytes - ENCODER_BASE_BYTES)
        by_memory = math.isqrt(spare // ENCODER_BYTES_PER_SUPERPOINT_PAIR)
        return min(self.max_superpoints, by_memory)

    def check(self, inputs: CloudInputs, field: str) -> None:
        """Raise InvalidPointCloud naming `field` when `inputs` breaks a bound."""
        num_superpoints = inputs.superpoints.shape[0]
        if num_superpoints < self.min_superpoints:
            raise InvalidPointCloud.build(
                field,
                f"the cloud spans only {num_superpoints} coarse voxels of {self.coarse_voxel:g} m",
                f"a cloud covering at least {self.min_superpoints} coarse voxels",
            )
        if num_superpoints > self.max_superpoints:
            raise InvalidPointCloud.build(
                field,
                f"the cloud forms {num_superpoints} superpoints (occupied coarse voxels of "
                f"{self.coarse_voxel:g} m)",
                f"at most {self.max_superpoints} superpoints (a LiDAR scan forms 150-600)",
            )
        if self.max_memory_bytes is not None:
            self._check_memory(inputs, field, self.max_memory_bytes)

    def _check_memory(self, inputs: CloudInputs, field: str, most_bytes: int) -> None:
        """The memory bound, naming the part of the estimate that dominates it."""
        estimate = encoder_memory_estimate(inputs)
        if estimate <= most_bytes:
            return
        num_superpoints = inputs.superpoints.shape[0]
        stage, entries = widest_stage_neighbors(inputs)
        num_points = inputs.pyramid.points[stage].shape[0]
        limit = f"at most {most_bytes / MIB:.0f} MiB"
        by_superpoints = ENCODER_BYTES_PER_SUPERPOINT_PAIR * num_superpoints**2
        # The rest of the estimate: the pyramid's neighbour entries and fine-stage points.
        if estimate - ENCODER_BASE_BYTES - by_superpoints > by_superpoints:
            # Stage voxels already thin the points, so only a volume filled with points (not
            # the surfaces a LiDAR samples) keeps this many: coarser voxels or a crop help.
            allowed = f"{limit} (voxelise the cloud coarser than {self.fine_voxel:g} m, or crop it)"
        else:
            allowed = f"{limit} (about {self.max_encodable_superpoints()} superpoints)"
        raise InvalidPointCloud.build(
            field,
            f"the cloud's {num_superpoints} superpoints and {num_points} stage-{stage} points "
            f"({entries} neighbour entries) need an estimated {estimate / MIB:.0f} MiB of "
            "encoder memory",
            allowed,
        )
