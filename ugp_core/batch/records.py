"""One results record per pair: the registration, its errors against the ground truth if any.

Record fields (JSON): pair_id, source, target, status ("done" | "error"), error (message or
null), transform (4x4 row-major or null), ok, confidence, inliers, num_correspondences,
estimator, attempts (the fallback chain's tries, see Registration.to_dict), gt_transform (4x4 or
null), rre (deg), rte (m), registered (RRE < 5 deg and RTE < 2 m; null without ground truth),
run (timings and cache hits; the one field that varies between runs, see results.py).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ugp_core.batch.manifest import PairSpec
from ugp_core.batch.results import RUN_FIELD
from ugp_core.metrics import is_registered, relative_rotation_error, relative_translation_error

REGISTRATION_FIELDS = (
    "ok",
    "confidence",
    "inliers",
    "num_correspondences",
    "estimator",
    "attempts",
)


def _matrix(transform: np.ndarray | None) -> list[list[float]] | None:
    return (
        None
        if transform is None
        else np.asarray(transform, dtype=np.float64).reshape(4, 4).tolist()
    )


def _base(pair: PairSpec) -> dict[str, Any]:
    return {
        "pair_id": pair.pair_id,
        "source": pair.source,
        "target": pair.target,
        "gt_transform": _matrix(pair.transform),
    }


def done_record(
    pair: PairSpec, registration: dict[str, Any], run: dict[str, Any]
) -> dict[str, Any]:
    """registration: transform (4x4 array or nested list) and REGISTRATION_FIELDS, e.g. a
    Registration's to_dict() or the service's JSON answer."""
    transform = np.asarray(registration["transform"], dtype=np.float64).reshape(4, 4)
    record = _base(pair) | {"status": "done", "error": None, "transform": _matrix(transform)}
    record |= {name: registration[name] for name in REGISTRATION_FIELDS}
    record["ok"] = bool(record["ok"])
    record["confidence"] = float(record["confidence"])
    record["inliers"] = int(record["inliers"])
    record["num_correspondences"] = int(record["num_correspondences"])
    rre = rte = registered = None
    if pair.transform is not None:
        rre = float(relative_rotation_error(transform[:3, :3], pair.transform[:3, :3]))
        rte = float(relative_translation_error(transform[:3, 3], pair.transform[:3, 3]))
        registered = bool(is_registered(rre, rte))
    return record | {"rre": rre, "rte": rte, "registered": registered, RUN_FIELD: run}


def error_record(pair: PairSpec, message: str, run: dict[str, Any]) -> dict[str, Any]:
    """A pair that cannot be registered for a reason that a rerun would meet again (unreadable
    file, too few points, refused by the service with 4xx)."""
    record = _base(pair) | {"status": "error", "error": message, "transform": None}
    record |= {name: None for name in REGISTRATION_FIELDS}
    return record | {
        "rre": None,
        "rte": None,
        "registered": None if pair.transform is None else False,
        RUN_FIELD: run,
    }


def is_failed(record: dict[str, Any]) -> bool:
    """An error, a registration the pipeline flags as not ok, or one off the ground truth."""
    return record["status"] != "done" or not record["ok"] or record["registered"] is False
