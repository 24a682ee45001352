"""The Ray path (local Ray, 2 actors) gives the same results file as the in-process path, and
each actor's cache serves its contiguous run of pairs."""

from __future__ import annotations

import os

import pytest

from helpers.ci_guard import require_module

ray = require_module("ray")

from helpers.batch_drives import chain_manifest, write_synthetic_drive  # noqa: E402
from helpers.fake_registrar import FACTORY, TESTS_DIR, FakeRegistrar  # noqa: E402
from ugp_core.batch.in_process import InProcessBackend  # noqa: E402
from ugp_core.batch.manifest import read_manifest  # noqa: E402
from ugp_core.batch.ray_runner import RayBackend, RayConfig, contiguous_chunks  # noqa: E402
from ugp_core.batch.registrar_spec import RegistrarSpec  # noqa: E402
from ugp_core.batch.results import ResultsFile, comparable_records  # noqa: E402
from ugp_core.batch.runner import run_batch  # noqa: E402

NUM_PAIRS = 30
CHUNK_PAIRS = 5


@pytest.fixture(scope="module")
def local_ray():
    # The fake registrar's module lives in tests/: the workers need it on their path.
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        runtime_env={
            "env_vars": {
                "PYTHONPATH": os.pathsep.join([str(TESTS_DIR), os.environ.get("PYTHONPATH", "")])
            }
        },
    )
    yield
    ray.shutdown()


def test_contiguous_chunks_cover_the_pairs_in_order():
    pairs = list(range(11))
    chunks = contiguous_chunks(pairs, 4)
    assert chunks == [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10]]
    with pytest.raises(ValueError):
        contiguous_chunks(pairs, 0)


@pytest.mark.slow  # starts a local Ray cluster
def test_ray_results_equal_in_process_results(local_ray, tmp_path):
    poses = write_synthetic_drive(tmp_path, num_frames=NUM_PAIRS + 1)
    pairs = read_manifest(chain_manifest(tmp_path, poses, tmp_path / "pairs.jsonl"))
    run_batch(pairs, InProcessBackend(FakeRegistrar()), tmp_path / "local.jsonl", progress=False)

    backend = RayBackend(
        RegistrarSpec(factory=FACTORY), RayConfig(actors=2, chunk_pairs=CHUNK_PAIRS)
    )
    # Resume on Ray from a partial file: the first 7 pairs were done in-process.
    partial = tmp_path / "ray.jsonl"
    run_batch(pairs[:7], InProcessBackend(FakeRegistrar()), partial, progress=False)
    outcome = run_batch(pairs, backend, partial, progress=False)
    assert (outcome.skipped, outcome.written) == (7, NUM_PAIRS - 7)
    assert comparable_records(partial) == comparable_records(tmp_path / "local.jsonl")

    records = list(ResultsFile(partial).load().values())[7:]
    assert {record["run"]["worker"] for record in records} == {"ray-actor-0", "ray-actor-1"}
    # Each chunk of c chain pairs needs c + 1 scans: only chunk boundaries are encoded twice.
    num_chunks = len(contiguous_chunks(pairs[7:], CHUNK_PAIRS))
    assert sum(backend.actor_encode_calls) == (NUM_PAIRS - 7) + num_chunks
