"""`ugp batch --server`: the same records as in-process through a live service (multipart
uploads, bounded concurrency), the pair's own 4xx as an error record, a dead service stops the
job."""

from __future__ import annotations

import numpy as np
import pytest

from helpers.ci_guard import require_module

require_module("fastapi")

from helpers.batch_drives import chain_manifest, write_manifest, write_synthetic_drive  # noqa: E402
from helpers.fake_registrar import FakeRegistrar  # noqa: E402
from helpers.live_service import live_server  # noqa: E402
from ugp_core.batch.in_process import InProcessBackend  # noqa: E402
from ugp_core.batch.manifest import read_manifest  # noqa: E402
from ugp_core.batch.results import ResultsFile, comparable_records  # noqa: E402
from ugp_core.batch.runner import run_batch  # noqa: E402
from ugp_core.batch.server_client import ServerBackend, ServerConfig, ServerError  # noqa: E402
from ugp_core.cli import main  # noqa: E402

NUM_PAIRS = 12


def test_server_records_equal_in_process_records(tmp_path):
    poses = write_synthetic_drive(tmp_path, num_frames=NUM_PAIRS + 1)
    manifest = chain_manifest(tmp_path, poses, tmp_path / "pairs.jsonl")
    pairs = read_manifest(manifest)
    run_batch(pairs, InProcessBackend(FakeRegistrar()), tmp_path / "local.jsonl", progress=False)
    with live_server(registrar=FakeRegistrar(encode_delay_s=0.01)) as server:
        assert (
            main(
                [
                    "batch",
                    str(manifest),
                    "--server",
                    server.url,
                    "--concurrency",
                    "3",
                    "--out",
                    str(tmp_path / "server.jsonl"),
                    "--no-progress",
                ]
            )
            == 0
        )
    assert comparable_records(tmp_path / "server.jsonl") == comparable_records(
        tmp_path / "local.jsonl"
    )
    # The service's cache (digest-keyed, single flight) encoded each scan once even with three
    # neighbouring pairs in flight (the service's own warm-up encodes are not in the records).
    records = ResultsFile(tmp_path / "server.jsonl").load().values()
    misses = sum(
        (not r["run"]["source_cache_hit"]) + (not r["run"]["target_cache_hit"]) for r in records
    )
    assert misses == NUM_PAIRS + 1


def test_a_refused_pair_is_an_error_record(tmp_path):
    poses = write_synthetic_drive(tmp_path, num_frames=3)
    scans = tmp_path / "sequences" / "00" / "velodyne"
    tiny = tmp_path / "tiny.bin"
    np.zeros((4, 4), np.float32).tofile(tiny)  # 4 points: below the fake's minimum
    pairs = [
        (str(scans / "000000.bin"), str(scans / "000001.bin"), None),
        (str(tiny), str(scans / "000002.bin"), None),
    ]
    manifest = write_manifest(tmp_path / "pairs.jsonl", pairs)
    with live_server(registrar=FakeRegistrar()) as server:
        outcome = run_batch(
            read_manifest(manifest),
            ServerBackend(ServerConfig(server.url)),
            tmp_path / "r.jsonl",
            progress=False,
        )
    assert outcome.written == 2
    good, refused = ResultsFile(tmp_path / "r.jsonl").load().values()
    assert good["status"] == "done" and good["registered"] is None and poses.shape == (3, 4, 4)
    assert (
        refused["status"] == "error"
        and refused["error"].startswith("HTTP 422")
        and refused["transform"] is None
    )


def test_an_unreachable_service_stops_the_job_without_records(tmp_path, capsys):
    poses = write_synthetic_drive(tmp_path, num_frames=3)
    manifest = chain_manifest(tmp_path, poses, tmp_path / "pairs.jsonl")
    with live_server(registrar=FakeRegistrar()) as server:
        url = server.url
    code = main(
        [
            "batch",
            str(manifest),
            "--server",
            url,
            "--out",
            str(tmp_path / "r.jsonl"),
            "--no-progress",
        ]
    )
    assert code == 1 and "rerun to resume" in capsys.readouterr().err
    assert ResultsFile(tmp_path / "r.jsonl").load() == {}
    with pytest.raises(ServerError):
        list(ServerBackend(ServerConfig(url)).records(read_manifest(manifest)))
