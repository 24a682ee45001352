"""Batch registration over manifests and drives: in-process, against the service, or on Ray.

Results are a resumable JSONL (results.py): one durable line per pair, finished pairs skipped
on rerun, records in manifest order and deterministic apart from their `run` field.
"""

from ugp_core.batch.manifest import ManifestError, PairSpec, read_manifest
from ugp_core.batch.registrar_spec import RegistrarSpec
from ugp_core.batch.results import ResultsFile, comparable_records
from ugp_core.batch.runner import BatchOutcome, run_batch
from ugp_core.pipeline.interfaces import ScanMatcher

__all__ = [
    "BatchOutcome",
    "ManifestError",
    "PairSpec",
    "RegistrarSpec",
    "ScanMatcher",
    "ResultsFile",
    "comparable_records",
    "read_manifest",
    "run_batch",
]
