"""Everything the network needs from one raw cloud, computed once in numpy (torch-free).

Training (ugp_core.model / ugp_core.train), the torch registration helper and the onnxruntime
pipeline all call `preprocess_cloud`, so there is exactly one implementation of preprocessing.

Per cloud (after an optional horizontal range crop, PreprocessConfig.max_range):
    pyramid               5-stage voxel pyramid (ugp_core.geometry.build_pyramid)
    bev_grid, bev_image   (H, W) float32 binary occupancy of the stage-0 points (fixed metric grid)
    superpoint_bev_index  (M, 2) int64 (u, v) BEV patch of each superpoint (pixel >> beta)
    partition             stage-1 (fine) points grouped into patches around the stage-4 superpoints
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ugp_core.config import NUM_ENCODER_STAGES as NUM_STAGES
from ugp_core.config import PreprocessConfig
from ugp_core.geometry import (
    BEVGrid,
    NodePartition,
    Pyramid,
    bev_grid,
    bev_patch_index,
    build_pyramid,
    point_to_node_partition,
    rasterize_bev,
)

FINE_STAGE = 1  # pyramid level of the dense features that point matching uses (the paper's)

# The per-cloud encoder's inputs, in order (torch's CloudEncoder, the ONNX graph, onnxruntime).
ENCODER_INPUT_NAMES: tuple[str, ...] = (
    *(f"points_{s}" for s in range(NUM_STAGES)),
    *(f"neighbors_{s}" for s in range(NUM_STAGES)),
    *(f"subsampling_{s}" for s in range(NUM_STAGES - 1)),
    *(f"upsampling_{s}" for s in range(NUM_STAGES - 1)),
    "bev_image",
    "superpoint_bev_index",
)
ENCODER_OUTPUT_NAMES: tuple[str, ...] = ("superpoint_feats", "fine_feats")


@dataclass(frozen=True)
class CloudInputs:
    pyramid: Pyramid
    bev_grid: BEVGrid
    bev_image: np.ndarray  # (H, W) float32 in {0, 1}
    superpoint_bev_index: np.ndarray  # (M, 2) int64 (u, v) into the BEV CNN output map
    partition: NodePartition  # fine points -> superpoint patches

    @property
    def superpoints(self) -> np.ndarray:
        """(M, 3) float32 coarsest-stage points."""
        return self.pyramid.points[-1]

    @property
    def fine_points(self) -> np.ndarray:
        """(N1, 3) float32 stage-1 points."""
        return self.pyramid.points[FINE_STAGE]


def crop_to_range(points: np.ndarray, max_range: float | None) -> np.ndarray:
    """Points (N, 3) within max_range m (horizontally) of the x/y median of the cloud.

    The median, not the origin, so that the crop also works for clouds given in a map frame; for a
    LiDAR scan it sits next to the sensor (returns are densest there). Keeps >= 1 point."""
    if max_range is None or len(points) == 0:
        return points
    centre = np.median(points[:, :2], axis=0)
    offsets = points[:, :2] - centre
    keep = np.einsum("ij,ij->i", offsets, offsets) <= max_range**2
    return points[keep] if keep.any() else points


def preprocess_cloud(points: np.ndarray, config: PreprocessConfig) -> CloudInputs:
    """points (N, 3) float32 raw cloud (N >= 1) -> CloudInputs (see module docstring)."""
    points = crop_to_range(np.ascontiguousarray(points, dtype=np.float32), config.max_range)
    pyramid = build_pyramid(points, config.pyramid)
    grid = bev_grid(pyramid.points[0], config.bev)
    superpoints = pyramid.points[-1]
    return CloudInputs(
        pyramid=pyramid,
        bev_grid=grid,
        bev_image=rasterize_bev(pyramid.points[0], grid),
        superpoint_bev_index=bev_patch_index(superpoints, grid, config.bev.num_poolings),
        partition=point_to_node_partition(
            pyramid.points[FINE_STAGE], superpoints, config.max_points_per_node
        ),
    )


def encoder_arrays(inputs: CloudInputs) -> tuple[np.ndarray, ...]:
    """Encoder inputs in ENCODER_INPUT_NAMES order: points_s (N_s, 3) float32, neighbors_s
    (N_s, K_s) int64, subsampling_s (N_{s+1}, K_s) int64, upsampling_s (N_s,) int64, bev_image
    (H, W) float32, superpoint_bev_index (M, 2) int64; all C-contiguous. The one flattening
    of a preprocessed cloud: torch's CloudEncoder, the ONNX export and onnxruntime all take it."""
    p = inputs.pyramid

    def floats(array: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(array, dtype=np.float32)

    def indices(array: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(array, dtype=np.int64)

    return (
        *(floats(x) for x in p.points),
        *(indices(x) for x in p.neighbors),
        *(indices(x) for x in p.subsampling),
        *(indices(x) for x in p.upsampling),
        floats(inputs.bev_image),
        indices(inputs.superpoint_bev_index),
    )


def named_encoder_arrays(inputs: CloudInputs) -> dict[str, np.ndarray]:
    """encoder_arrays by name (ENCODER_INPUT_NAMES -> array), as an onnxruntime feed."""
    return dict(zip(ENCODER_INPUT_NAMES, encoder_arrays(inputs), strict=True))
