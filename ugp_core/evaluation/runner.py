"""Run a protocol: every condition x distance split over the test sequences, one record a pair.

Records go to a resumable JSONL (the batch job's ResultsFile), so an interrupted evaluation
continues where it stopped; they hold the errors against the ground truth, IR from the
correspondences the registrar returns, and the run's timings under `run`.

Encodings of clean scans are cached by (sequence, frame) across pairs and splits: a scan is
encoded once per evaluation however many pairs use it. Noisy and sparse variants draw their
corruption per pair (ugp_core.data.PairDataset), so those scans are encoded per pair.

Drives whose poses are estimates (a scan folder: SLAM output) keep only the pairs whose ground truth
passes the ICP check of ugp_core.evaluation.pose_check; the others are left out, and counted.

PIR comes from the registration's superpoint matches and the two encodings' patches (0.6 m,
ugp_core.metrics.patch_inlier_ratio, as in training validation). A registrar whose results carry
no superpoint matches, or whose encodings have no patches, gets pir = None (the table says n/a).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from ugp_core.batch.results import RUN_FIELD, ResultsFile
from ugp_core.data.pairs import PairDataset
from ugp_core.data.registration_pair import RegistrationPair
from ugp_core.evaluation.datasets import TestData, select_test_data
from ugp_core.evaluation.pose_check import evaluated_items
from ugp_core.evaluation.protocols import Condition, Protocol
from ugp_core.evaluation.tables import distance_label
from ugp_core.io import PointCloudError
from ugp_core.metrics import inlier_ratio, is_registered, patch_inlier_ratio, registration_errors
from ugp_core.pipeline.cache import MIB, EncodingCache
from ugp_core.pipeline.interfaces import ScanMatcher

PIR_NOTE = (
    "PIR: n/a, this registrar's results carry no superpoint matches; IR from its point "
    "correspondences."
)


@dataclass(frozen=True)
class EvaluationConfig:
    distances: tuple[float, ...]
    max_pairs: int | None = None  # per condition and split; an evenly spaced subset
    cache_mb: float = 2048.0
    seed: int = 0  # of the noise / sparse corruption


def superpoint_match_pir(
    source: Any, target: Any, registration: Any, transform_gt: np.ndarray
) -> float | None:
    """PIR of registration.superpoint_matches ((P, 2) int64, or absent) over the patches of the
    two encodings (each with a `patches(nodes)` method, see ugp_core.pipeline.Encoding); None
    when either is missing."""
    matches = getattr(registration, "superpoint_matches", None)
    if matches is None or not (hasattr(source, "patches") and hasattr(target, "patches")):
        return None
    src_points, _, src_masks = source.patches(matches[:, 0])
    tgt_points, _, tgt_masks = target.patches(matches[:, 1])
    return patch_inlier_ratio(src_points, tgt_points, src_masks, tgt_masks, transform_gt)


def evaluation_record(
    pair_id: str,
    condition: Condition,
    split: float,
    pair: RegistrationPair,
    registration: Any,
    pir: float | None = None,
) -> dict[str, Any]:
    """The record of one evaluated pair (see module docstring); pir from superpoint_match_pir."""
    transform = np.asarray(registration.transform, np.float64)
    rre, rte = registration_errors(transform, pair.transform)
    correspondences = registration.correspondences
    ir = None
    if correspondences is not None:
        ir = inlier_ratio(correspondences[:, :3], correspondences[:, 3:6], pair.transform)
    return {
        "pair_id": pair_id,
        "condition": condition.label,
        "distance": float(split),
        "sequence": pair.sequence,
        "source_index": int(pair.source_index),
        "target_index": int(pair.target_index),
        "pair_distance": float(pair.distance),
        "estimator": registration.estimator,
        "hypothesis": int(getattr(registration, "hypothesis", 0)),
        "attempts": [attempt.to_dict() for attempt in getattr(registration, "attempts", ())],
        "transform": transform.tolist(),
        "gt_transform": np.asarray(pair.transform, np.float64).tolist(),
        "rre": float(rre),
        "rte": float(rte),
        "registered": bool(is_registered(rre, rte)),
        "ir": ir,
        "pir": pir,
        "ok": bool(registration.ok),
        "confidence": float(registration.confidence),
        "inliers": int(registration.inliers),
        "num_correspondences": int(registration.num_correspondences),
        "alignment_sharpness": float(getattr(registration, "alignment_sharpness", 0.0)),
        "facing_sharpness": getattr(registration, "facing_sharpness", None),
        "corridor_shift": float(getattr(registration, "corridor_shift", 0.0)),
        RUN_FIELD: {"timings_ms": dict(registration.timings_ms)},
    }


def failed_record(
    pair_id: str, condition: Condition, split: float, pair: RegistrationPair, message: str
) -> dict[str, Any]:
    """A pair the pipeline refused: no estimate, counted as not registered."""
    return {
        "pair_id": pair_id,
        "condition": condition.label,
        "distance": float(split),
        "sequence": pair.sequence,
        "source_index": int(pair.source_index),
        "target_index": int(pair.target_index),
        "pair_distance": float(pair.distance),
        "estimator": condition.estimator,
        "transform": None,
        "gt_transform": np.asarray(pair.transform, np.float64).tolist(),
        "rre": None,
        "rte": None,
        "registered": False,
        "ir": None,
        "pir": None,
        "error": message,
        RUN_FIELD: {},
    }


class ProtocolEvaluation:
    """test_data: sensor -> TestData (datasets.open_test_data); sensor: the one to use for
    conditions without a sensor of their own when there are several (--sensor)."""

    def __init__(
        self,
        registrar: ScanMatcher,
        protocol: Protocol,
        test_data: dict[str, TestData],
        config: EvaluationConfig,
        sensor: str | None = None,
    ) -> None:
        self.registrar = registrar
        self.protocol = protocol
        self.config = config
        self.cache: EncodingCache[Any] = EncodingCache(int(config.cache_mb * MIB))
        # Resolved up front so that an ambiguous choice fails before any registration.
        self.data = {
            condition.label: select_test_data(test_data, condition.sensor, sensor)
            for condition in protocol.conditions
        }
        self._ground_truth_ok: dict[tuple[str, int, int], bool] = {}
        self.dropped_pairs: dict[float, int] = {}  # distance -> pairs left out by the pose check

    def _encode(self, points: np.ndarray, key: str | None) -> Any:
        if key is None:
            return self.registrar.encode(points)
        return self.cache.get_or_compute(key, lambda: self.registrar.encode(points))[0]

    def _jobs(self) -> list[tuple[Condition, float, str, PairDataset, int]]:
        jobs = []
        for condition in self.protocol.conditions:
            data = self.data[condition.label]
            if data is None:
                continue
            for distance in self.config.distances:
                dataset = PairDataset(
                    data.sequences, distance, variant=condition.variant, seed=self.config.seed
                )
                items, self.dropped_pairs[distance] = evaluated_items(
                    dataset, self.config.max_pairs, self._ground_truth_ok
                )
                jobs += [(condition, distance, data.name, dataset, item) for item in items]
        return jobs

    def run(self, results_path: str | Path, progress: bool = True) -> list[dict[str, Any]]:
        """Evaluate every pending pair into results_path; returns all records of this protocol."""
        results = ResultsFile(results_path)
        done = results.load()
        records = []
        jobs = tqdm(
            self._jobs(), desc=f"eval {self.protocol.name}", unit="pair", disable=not progress
        )
        for condition, distance, data_name, dataset, item in jobs:
            s, i, j = dataset.index[item]
            sequence = f"{data_name}/{dataset.sequences[s].name}"
            pair_id = f"{condition.label}@{distance_label(distance)}m/{sequence}/{i:06d}-{j:06d}"
            if pair_id in done:
                records.append(done[pair_id])
                continue
            pair = dataset[item]
            clean = condition.variant is None
            try:
                source = self._encode(pair.source, f"{sequence}/{i}" if clean else None)
                target = self._encode(pair.target, f"{sequence}/{j}" if clean else None)
                registration = self.registrar.match(
                    source,
                    target,
                    estimator=condition.estimator,
                    return_correspondences=True,
                    refine=condition.refine,
                    fallback=condition.fallback,
                )
            except PointCloudError as exc:  # a scan the pipeline refuses (too few after FPS, ...)
                record = failed_record(
                    pair_id, condition, distance, pair, f"{type(exc).__name__}: {exc}"
                )
            else:
                pir = superpoint_match_pir(source, target, registration, pair.transform)
                record = evaluation_record(pair_id, condition, distance, pair, registration, pir)
            results.append(record)
            records.append(record)
        return records
