"""Registrar: the inference pipeline shared by the service, the CLI and batch jobs.

    read (ugp_core.io, paths only) -> validate -> preprocess_cloud (numpy) -> encode (onnxruntime)
    -> match (numpy coarse-to-fine, ugp_core.pipeline.coarse_to_fine) -> estimate (RANSAC / SC2 /
    LGR) -> refine (ugp_core.pipeline.refine) -> confidence (ugp_core.pipeline.scoring), the
    last three repeated by the fallback chain while the answer is not ok
    (ugp_core.pipeline.fallback) -> the corridor search on the chain's answer when it is not
    locked along the road (ugp_core.pipeline.refine.relocate_along_road)

`encode` and `match` are separate so that encodings can be cached: a scan's encoding does not
depend on the scan it is matched against. No torch anywhere on this path.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import os
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor, wait
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from ugp_core.assets import bundled_model_path
from ugp_core.config import DEFAULT_ESTIMATOR, ESTIMATORS
from ugp_core.io import read_points
from ugp_core.matching.refinement import TargetIndex
from ugp_core.pipeline.coarse_to_fine import (
    PairMatches,
    estimate_transform,
    inlier_mask,
    match_encodings,
    subset,
)
from ugp_core.pipeline.confidence import ConfidenceModel
from ugp_core.pipeline.encoder_limits import MAX_SUPERPOINTS, EncoderLimits
from ugp_core.pipeline.encoding import Encoding
from ugp_core.pipeline.fallback import DEFAULT_FALLBACK, ChainStep, FallbackConfig, run_chain
from ugp_core.pipeline.heap import retain_freed_memory
from ugp_core.pipeline.onnx_encoder import OnnxEncoder
from ugp_core.pipeline.refine import (
    CORRIDOR_TRIGGER,
    Refinement,
    refine_transform,
    relocate_along_road,
)
from ugp_core.pipeline.registration import Registration
from ugp_core.pipeline.scoring import score_alignment
from ugp_core.pipeline.validation import validate_points
from ugp_core.preprocess import preprocess_cloud

DEFAULT_MODEL_PATH = bundled_model_path()
LAZY_NUMPY_MODULES = ("numpy.random", "numpy.ma")

PointSource = np.ndarray | str | os.PathLike


def _import_lazy_numpy_modules() -> None:
    for name in LAZY_NUMPY_MODULES:
        importlib.import_module(name)


@contextmanager
def _timed(timings: dict[str, float], stage: str) -> Iterator[None]:
    """Add the wall time of the block to timings[stage] (ms)."""
    start = time.perf_counter()
    try:
        yield
    finally:
        timings[stage] = timings.get(stage, 0.0) + 1e3 * (time.perf_counter() - start)


class Registrar:
    """Registers LiDAR scans with an exported UGP encoder (onnxruntime, CPU).

    model_path: .onnx file from `ugp export` (None: the bundled ugp_core/assets/ugp_compact.onnx);
    num_threads: onnxruntime intra-op threads (None: onnxruntime's default);
    max_superpoints: clouds forming more superpoints are refused before the encoder (its memory
    grows with their square, see MAX_SUPERPOINTS);
    max_encoder_memory_bytes: clouds whose estimated encoder memory
    (onnx_encoder.encoder_memory_estimate) exceeds it are refused before the encoder (None: no
    such bound);
    fallback: the chain of further estimators tried when an answer is not ok
    (ugp_core.pipeline.fallback; None: every answer comes from the requested estimator alone);
    memory_arena: run the encoder on onnxruntime's CPU arena, kept for the process's life (for a
    process that registers one pair: faster and lower-peaked on LiDAR scans, above the memory
    estimate on dense volumes; see OnnxEncoder).
    Creating one calls ugp_core.pipeline.heap.retain_freed_memory: from then on the process keeps
    freed blocks (up to $UGP_HEAP_RETAIN_MB, default 1024) for the next encoder run instead of
    faulting them in again (a cold pair 1.4x faster, measured there); UGP_HEAP_RETAIN_MB=0 leaves
    glibc's thresholds alone.
    Attributes: metadata (dict, every decoded ONNX metadata key), config (UGPConfig),
    min_points (smallest point count that can form the superpoint level), limits (EncoderLimits:
    what a preprocessed cloud may be), model_path.
    """

    def __init__(
        self,
        model_path: str | os.PathLike | None = None,
        num_threads: int | None = None,
        max_superpoints: int = MAX_SUPERPOINTS,
        max_encoder_memory_bytes: int | None = None,
        fallback: FallbackConfig | None = DEFAULT_FALLBACK,
        memory_arena: bool = False,
    ):
        path = Path(model_path) if model_path is not None else DEFAULT_MODEL_PATH
        if not path.is_file():
            raise FileNotFoundError(
                f"{path}: no model file (write one with `ugp export CHECKPOINT --out {path}`)"
            )
        self.model_path = path
        retain_freed_memory()
        # numpy imports numpy.random (RANSAC's generator) and numpy.ma (np.median's NaN check) on
        # first use: ~23 ms of Python under the GIL that a one-shot run would otherwise pay in
        # the middle of its registration; here they load while onnxruntime builds its session
        # with the GIL released.
        preload = threading.Thread(target=_import_lazy_numpy_modules, name="ugp-preload")
        preload.start()
        self._encoder = OnnxEncoder(path, num_threads, memory_arena=memory_arena)
        preload.join()
        self._model = self._encoder.metadata
        self.config = self._model.config
        self.metadata: dict[str, Any] = self._model.values
        pyramid = self.config.preprocess.pyramid
        # The attention's triplet angles need angle_k + 1 superpoints, and every superpoint is a
        # distinct coarse voxel, so fewer points can never work; a cloud with enough points but
        # too small an extent is refused after voxelisation (see encode).
        self.limits = EncoderLimits(
            min_superpoints=self.config.model.angle_k + 1,
            max_superpoints=int(max_superpoints),
            max_memory_bytes=max_encoder_memory_bytes,
            coarse_voxel=pyramid.voxel(pyramid.num_stages - 1),
            fine_voxel=pyramid.voxel(0),
        )
        self.min_points = self.limits.min_superpoints
        self.fallback = fallback
        # register() prepares its two clouds side by side; idle threads cost nothing.
        self._cloud_pool = ThreadPoolExecutor(max_workers=2, thread_name_prefix="ugp-cloud")

    @property
    def max_superpoints(self) -> int:
        return self.limits.max_superpoints

    def max_encodable_superpoints(self) -> int:
        """Most superpoints a cloud may form (EncoderLimits.max_encodable_superpoints)."""
        return self.limits.max_encodable_superpoints()

    @property
    def model_name(self) -> str:
        return self._model.name

    @property
    def model_version(self) -> str:
        return self._model.version

    @property
    def dustbin_score(self) -> float:
        """The model's optimal-transport dustbin score (match_encodings takes it)."""
        return self._model.dustbin_score

    def confidence_model(self, estimator: str = DEFAULT_ESTIMATOR) -> ConfidenceModel:
        """The calibrated confidence model of `estimator` (UNCALIBRATED_PRIOR if none is stored)."""
        return self._model.confidence_model(estimator)

    def relocated_confidence_model(self, estimator: str = DEFAULT_ESTIMATOR) -> ConfidenceModel:
        """The confidence model of answers the corridor search moved (RELOCATED of
        ugp_core.pipeline.confidence; `estimator`'s when the model has none)."""
        return self._model.relocated_confidence_model(estimator)

    def encode(self, points: np.ndarray, field: str = "points") -> Encoding:
        """points (N, 3) float32 (any real dtype accepted) -> Encoding.
        Raises InvalidPointCloud naming `field` for unusable input."""
        return self._encode(points, field, {})

    def _encode(
        self,
        points: np.ndarray,
        field: str,
        timings: dict[str, float],
        as_target: bool = False,
    ) -> Encoding:
        """as_target: also build the encoding's target_index (refinement's KD-tree and normals)
        before the encoder runs, timed as "preprocess": register() does so for its target, whose
        encode waits for the source's (see OnnxEncoder), which takes the index off the match's
        critical path."""
        points = validate_points(points, field, self.min_points)
        with _timed(timings, "preprocess"):
            inputs = preprocess_cloud(points, self.config.preprocess)
        self.limits.check(inputs, field)
        index = None
        if as_target:
            with _timed(timings, "preprocess"):
                index = TargetIndex.build(inputs.fine_points)
        superpoint_features, fine_features = self._encoder.run(inputs, timings)
        return Encoding.from_cloud_inputs(inputs, superpoint_features, fine_features, index)

    def match(
        self,
        source: Encoding,
        target: Encoding,
        estimator: str = DEFAULT_ESTIMATOR,
        return_correspondences: bool = False,
        refine: bool = True,
        fallback: bool = True,
    ) -> Registration:
        """Register two encodings of this model; the transform maps source into target.
        refine: ICP refinement after the global estimate (ugp_core.pipeline.refine);
        fallback: when `estimator`'s answer is not ok, run the registrar's fallback chain
        (ugp_core.pipeline.fallback; never when the registrar has none).
        timings_ms: match, estimate, refine (estimate and refine summed over the attempts)."""
        return self._match(source, target, estimator, return_correspondences, {}, refine, fallback)

    def _pair_matches(
        self, source: Encoding, target: Encoding, estimator: str, timings: dict[str, float]
    ) -> PairMatches:
        """The coarse-to-fine matches every candidate of a pair shares (timed as "match"), once
        `estimator` is known to exist."""
        if estimator not in ESTIMATORS:
            raise ValueError(f"unknown estimator {estimator!r}; allowed: {', '.join(ESTIMATORS)}")
        with _timed(timings, "match"):
            return match_encodings(source, target, self.config.matching, self.dustbin_score)

    def match_with_features(
        self,
        source: Encoding,
        target: Encoding,
        estimator: str = DEFAULT_ESTIMATOR,
        alternatives: int = 0,
        timings: dict[str, float] | None = None,
    ) -> list[tuple[Registration, np.ndarray]]:
        """The candidates of `estimator` on all correspondences and of `alternatives` alternative
        hypotheses after it (ugp_core.pipeline.fallback.ChainStep), each with the (6,) float64
        confidence features (FEATURE_NAMES of ugp_core.pipeline.confidence) that
        export/calibrate_confidence.py fits on; no fallback chain. `timings` is extended in place
        when given."""
        timings = {} if timings is None else timings
        matches = self._pair_matches(source, target, estimator, timings)
        steps = FallbackConfig(alternatives=alternatives).order(estimator)[: 1 + alternatives]
        excluded = np.zeros(len(matches.correspondences), bool)
        candidates = []
        for step in steps:
            registration, features, inliers = self._candidate(
                source, target, matches, step, excluded, False, timings, True
            )
            excluded |= inliers
            candidates.append((registration, features))
        return candidates

    def _match(
        self,
        source: Encoding,
        target: Encoding,
        estimator: str,
        return_correspondences: bool,
        timings: dict[str, float],
        refine: bool,
        fallback: bool,
    ) -> Registration:
        """The registration, its attempts filled in."""
        matches = self._pair_matches(source, target, estimator, timings)
        excluded = np.zeros(len(matches.correspondences), bool)

        def attempt(step: ChainStep) -> Registration:
            registration, _, inliers = self._candidate(
                source, target, matches, step, excluded, return_correspondences, timings, refine
            )
            excluded[inliers] = True  # later alternatives look beyond this candidate
            return registration

        chain = self.fallback if fallback else None
        steps = (ChainStep(estimator),) if chain is None else chain.order(estimator)
        budget_ms = math.inf if chain is None else chain.budget_ms
        answer = run_chain(steps, attempt, budget_ms)
        loose = answer.alignment_sharpness < CORRIDOR_TRIGGER
        if not (refine and loose and self.config.matching.refine_iterations > 0):
            return answer
        # Once, on the chain's answer: the chain's budget goes to its hypotheses, and the search's
        # own cost is bounded (ugp_core.matching.corridor_search).
        step = ChainStep(answer.estimator, answer.hypothesis)
        moved = self._relocated(
            source, target, matches, step, answer.transform, return_correspondences, timings
        )
        if moved is None:
            return answer
        return dataclasses.replace(moved[0], attempts=answer.attempts)

    def _relocated(
        self,
        source: Encoding,
        target: Encoding,
        matches: PairMatches,
        step: ChainStep,
        transform: np.ndarray,
        return_correspondences: bool,
        timings: dict[str, float],
    ) -> tuple[Registration, np.ndarray] | None:
        """The corridor search from the refined `transform` (4, 4) (relocate_along_road, timed as
        "refine"), scored with the re-located confidence model: (registration, (6,) features), or
        None when the alignment stays."""
        with _timed(timings, "refine"):
            relocated = relocate_along_road(source, target, transform, self.config.matching)
        if relocated is None:
            return None
        return self._scored(
            source,
            target,
            matches,
            step,
            relocated,
            return_correspondences,
            timings,
            confidence_model=self.relocated_confidence_model(step.estimator),
        )

    def relocations_with_features(
        self,
        source: Encoding,
        target: Encoding,
        starts: list[np.ndarray],
        estimator: str = DEFAULT_ESTIMATOR,
    ) -> list[tuple[Registration, np.ndarray]]:
        """The answers the corridor search makes of alignments `starts` ((4, 4) each), as
        registration would from a chain answer there: each start refined, and searched when not
        locked along the road; every moved one with its (6,) confidence features, scored with the
        re-located model (what export/calibrate_confidence.py fits it on)."""
        matching = self.config.matching
        matches = self._pair_matches(source, target, estimator, {})
        found = []
        for start in starts:
            refined = refine_transform(source, target, start, matching)
            if refined.alignment_sharpness >= CORRIDOR_TRIGGER:
                continue
            moved = self._relocated(
                source, target, matches, ChainStep(estimator), refined.transform, False, {}
            )
            if moved is not None:
                found.append(moved)
        return found

    def _candidate(
        self,
        source: Encoding,
        target: Encoding,
        matches: PairMatches,
        step: ChainStep,
        excluded: np.ndarray,
        return_correspondences: bool,
        timings: dict[str, float],
        refine: bool,
    ) -> tuple[Registration, np.ndarray, np.ndarray]:
        """One step's answer on the pair's matches: estimate (an alternative on the
        correspondences outside `excluded` (C,) bool), refine, score. Returns the registration,
        its (6,) confidence features and the (C,) bool inliers of its global estimate among all
        correspondences (what `inliers` counts)."""
        matching = self.config.matching
        correspondences = matches.correspondences
        with _timed(timings, "estimate"):
            usable = subset(correspondences, ~excluded) if step.hypothesis else correspondences
            transform, _ = estimate_transform(usable, step.estimator, matching)
            inliers = inlier_mask(correspondences, transform, matching.acceptance_radius)
        with _timed(timings, "refine"):
            refinement = refine_transform(
                source,
                target,
                transform,
                matching if refine else dataclasses.replace(matching, refine_iterations=0),
            )
        registration, features = self._scored(
            source, target, matches, step, refinement, return_correspondences, timings, inliers
        )
        return registration, features, inliers

    def _scored(
        self,
        source: Encoding,
        target: Encoding,
        matches: PairMatches,
        step: ChainStep,
        refinement: Refinement,
        return_correspondences: bool,
        timings: dict[str, float],
        inliers: np.ndarray | None = None,
        confidence_model: ConfidenceModel | None = None,
    ) -> tuple[Registration, np.ndarray]:
        """ugp_core.pipeline.scoring.score_alignment with this registrar's settings and
        confidence_model (None: step.estimator's), timed as "estimate"."""
        with _timed(timings, "estimate"):
            return score_alignment(
                source,
                target,
                matches,
                step,
                refinement,
                confidence_model
                if confidence_model is not None
                else self.confidence_model(step.estimator),
                acceptance_radius=self.config.matching.acceptance_radius,
                coarse_voxel=self.limits.coarse_voxel,
                return_correspondences=return_correspondences,
                timings=timings,
                inliers=inliers,
            )

    def register(
        self,
        source: PointSource,
        target: PointSource,
        estimator: str = DEFAULT_ESTIMATOR,
        return_correspondences: bool = False,
        refine: bool = True,
        fallback: bool = True,
    ) -> Registration:
        """Register two clouds: (N, 3) arrays, or paths of any format ugp_core.io reads.
        The two clouds are read and preprocessed concurrently (two threads: numpy releases the
        GIL) and encoded as the encoder admits runs (one at a time with its default threads, see
        OnnxEncoder), so timings_ms read, preprocess and encode are sums over both clouds that
        may overlap in time (encode: run time, not the wait for a turn; preprocess includes the
        target's refinement index, built while the source encodes); match, estimate, refine
        and total are wall times. refine, fallback: as for `match`. A bad source is reported
        before a bad target."""
        start = time.perf_counter()

        def prepare(field: str, cloud: PointSource) -> tuple[Encoding, dict[str, float]]:
            own = {"read": 0.0}
            if isinstance(cloud, (str, os.PathLike)):
                with _timed(own, "read"):
                    cloud = read_points(cloud)
            return self._encode(cloud, field, own, as_target=field == "target"), own

        futures = [
            self._cloud_pool.submit(prepare, f, c)
            for f, c in (("source", source), ("target", target))
        ]
        # Both finish before anything is reported, so a refused source never leaves the target's
        # work running behind the caller's back.
        wait(futures)
        prepared = [future.result() for future in futures]
        timings = {
            stage: sum(own.get(stage, 0.0) for _, own in prepared)
            for stage in ("read", "preprocess", "encode")
        }
        (source_encoding, _), (target_encoding, _) = prepared
        registration = self._match(
            source_encoding,
            target_encoding,
            estimator,
            return_correspondences,
            timings,
            refine,
            fallback,
        )
        timings["total"] = 1e3 * (time.perf_counter() - start)
        return registration
