"""One scan's encoding: what matching needs from a cloud, independent of its partner scan.

The encoder sees one cloud at a time (no cross-attention), so an Encoding can be cached and matched
against any number of other scans encoded by the SAME model. It is serialised with np.savez (no
pickle), so bytes from an untrusted store cannot execute code when loaded.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, fields
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from ugp_core.preprocess import CloudInputs

if TYPE_CHECKING:
    from ugp_core.matching.refinement import TargetIndex

ENCODING_FORMAT = "ugp-encoding-v1"
_FORMAT_KEY = "format"
# Bytes per fine point of the lazily built `target_index` (KDTree: float64 points, pykdtree's
# uint32 order and nodes; float64 normals): 63 held, measured as the RSS growth over
# TargetIndex.build of 1M uniform points, malloc_trim before and after.
TARGET_INDEX_BYTES_PER_POINT = 80


@dataclass(frozen=True)
class Encoding:
    """Arrays of one encoded scan (M superpoints, N1 fine points, K points per patch).

    superpoints:          (M, 3) float32  coarsest pyramid stage (stage 4)
    superpoint_features:  (M, d) float32  unit rows, for coarse matching
    fine_points:          (N1, 3) float32 stage-1 points
    fine_features:        (N1, df) float32 dense features, for point matching
    node_masks:           (M,) bool       superpoint owns >= 1 fine point
    knn_indices:          (M, K) int64    fine points of each superpoint's patch, pad = N1
    knn_masks:            (M, K) bool     real (non-padding) patch entries
    """

    superpoints: np.ndarray
    superpoint_features: np.ndarray
    fine_points: np.ndarray
    fine_features: np.ndarray
    node_masks: np.ndarray
    knn_indices: np.ndarray
    knn_masks: np.ndarray

    def __post_init__(self) -> None:
        m, n1 = self.superpoints.shape[0], self.fine_points.shape[0]
        expected = {
            "superpoints": ((m, 3), np.float32),
            "superpoint_features": ((m, self.superpoint_features.shape[-1]), np.float32),
            "fine_points": ((n1, 3), np.float32),
            "fine_features": ((n1, self.fine_features.shape[-1]), np.float32),
            "node_masks": ((m,), np.bool_),
            "knn_indices": ((m, self.knn_indices.shape[-1]), np.int64),
            "knn_masks": (self.knn_indices.shape, np.bool_),
        }
        for name, (shape, dtype) in expected.items():
            array = getattr(self, name)
            if array.shape != shape or array.dtype != dtype:
                raise ValueError(
                    f"Encoding.{name}: got {array.shape} {array.dtype}, expected {shape} "
                    f"{np.dtype(dtype)}"
                )

    @classmethod
    def from_cloud_inputs(
        cls,
        inputs: CloudInputs,
        superpoint_features: np.ndarray,
        fine_features: np.ndarray,
        target_index: TargetIndex | None = None,
    ) -> Encoding:
        """Encoding of a preprocessed cloud and its encoder outputs ((M, d), (N1, df) float32).
        target_index: TargetIndex.build(inputs.fine_points) made beforehand, kept as the
        encoding's `target_index` (None: built on first use)."""
        partition = inputs.partition
        encoding = cls(
            superpoints=np.ascontiguousarray(inputs.superpoints, dtype=np.float32),
            superpoint_features=np.ascontiguousarray(superpoint_features, dtype=np.float32),
            fine_points=np.ascontiguousarray(inputs.fine_points, dtype=np.float32),
            fine_features=np.ascontiguousarray(fine_features, dtype=np.float32),
            node_masks=np.ascontiguousarray(partition.node_masks, dtype=bool),
            knn_indices=np.ascontiguousarray(partition.knn_indices, dtype=np.int64),
            knn_masks=np.ascontiguousarray(partition.knn_masks, dtype=bool),
        )
        if target_index is not None:
            encoding.__dict__["target_index"] = target_index  # the cached_property's slot
        return encoding

    def patches(
        self, nodes: np.ndarray, width: int | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The patches of superpoints `nodes` (P,) int64, cut to their first `width` entries
        (None: all K; patches are front-packed, so a width of at least the largest patch of
        `nodes` loses nothing): (P, W, 3) float32 points, (P, W, df) float32 features, (P, W)
        bool masks; padding entries are zeros."""
        indices = self.knn_indices[nodes, :width]
        masks = self.knn_masks[nodes, :width]
        # Padding indices are N1; clip them to a real row, then zero them (no padded copy of
        # the (N1, df) features per call).
        gather = np.minimum(indices, self.fine_points.shape[0] - 1)
        points = self.fine_points[gather]
        features = self.fine_features[gather]
        points[~masks] = 0.0
        features[~masks] = 0.0
        return points, features, masks

    @cached_property
    def target_index(self) -> TargetIndex:
        """KD-tree and surface normals of the fine points, for refinement when this scan is the
        target: built on first use and kept with this object (not serialised, so an encoding
        read from a store builds its own), so matching one target against many sources builds
        it once."""
        from ugp_core.matching.refinement import TargetIndex

        return TargetIndex.build(self.fine_points)

    @property
    def nbytes(self) -> int:
        """Memory held by the arrays plus a bound on target_index, built or not, so that the
        figure an encoding cache accounts for never changes while the entry is stored."""
        arrays = sum(getattr(self, f.name).nbytes for f in fields(self))
        return int(arrays + TARGET_INDEX_BYTES_PER_POINT * self.fine_points.shape[0])

    def to_bytes(self) -> bytes:
        """Uncompressed .npz bytes (feature arrays are float noise to a compressor)."""
        buffer = io.BytesIO()
        np.savez(
            buffer,
            allow_pickle=False,  # plain arrays only, as from_bytes loads them
            **{_FORMAT_KEY: np.array(ENCODING_FORMAT)},
            **{f.name: getattr(self, f.name) for f in fields(self)},
        )
        return buffer.getvalue()

    @classmethod
    def from_bytes(cls, data: bytes) -> Encoding:
        """Inverse of to_bytes. Raises ValueError for bytes that are not an encoding of this
        format."""
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as archive:
                arrays = {name: archive[name] for name in archive.files}
        except (OSError, ValueError, EOFError) as exc:
            raise ValueError(f"not a serialised Encoding: {exc}") from exc
        found = str(arrays.pop(_FORMAT_KEY, "<missing>"))
        if found != ENCODING_FORMAT:
            raise ValueError(f"encoding format {found!r}, expected {ENCODING_FORMAT!r}")
        names = {f.name for f in fields(cls)}
        if set(arrays) != names:
            raise ValueError(f"encoding arrays {sorted(arrays)}, expected {sorted(names)}")
        return cls(**arrays)
