"""`ugp batch` killed midway and rerun gives the same results file as an uninterrupted run, and
encodes each scan of a drive once."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from helpers.batch_drives import chain_manifest, write_synthetic_drive
from helpers.fake_registrar import ENCODE_DELAY_ENV, FACTORY, TESTS_DIR, FakeRegistrar
from ugp_core.batch.in_process import InProcessBackend
from ugp_core.batch.manifest import read_manifest
from ugp_core.batch.results import ResultsFile, comparable_records
from ugp_core.batch.runner import run_batch
from ugp_core.batch.sequence import sequence_pairs
from ugp_core.cli import main

NUM_PAIRS = 30
KILL_AFTER_LINES = 8
SUBPROCESS_TIMEOUT_S = 60.0


@pytest.fixture(scope="module")
def drive(tmp_path_factory) -> tuple[Path, np.ndarray, Path]:
    root = tmp_path_factory.mktemp("drive")
    poses = write_synthetic_drive(root, num_frames=NUM_PAIRS + 1)
    return root, poses, chain_manifest(root, poses, root / "pairs.jsonl")


def _count_lines(path: Path) -> int:
    return path.read_bytes().count(b"\n") if path.exists() else 0


def _batch_process(manifest: Path, out: Path, delay_s: float, sigint: object) -> subprocess.Popen:
    """`ugp batch` in a child whose SIGINT disposition is `sigint` when it starts (SIG_DFL, or
    SIG_IGN as a background job gets it), whatever this test process has."""
    python_path = os.pathsep.join([str(TESTS_DIR), os.environ.get("PYTHONPATH", "")])
    env = os.environ | {"PYTHONPATH": python_path, ENCODE_DELAY_ENV: str(delay_s)}
    command = [
        sys.executable,
        "-m",
        "ugp_core.cli",
        "batch",
        str(manifest),
        "--out",
        str(out),
        "--registrar-factory",
        FACTORY,
        "--no-progress",
    ]
    return subprocess.Popen(
        command,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, sigint),
    )


@pytest.mark.parametrize(
    ("kill_signal", "sigint"),
    [
        (signal.SIGKILL, signal.SIG_DFL),
        (signal.SIGINT, signal.SIG_DFL),
        (signal.SIGINT, signal.SIG_IGN),
    ],
    ids=["SIGKILL", "SIGINT", "SIGINT-parent-ignored"],
)
def test_killed_run_resumes_to_the_uninterrupted_file(drive, tmp_path, kill_signal, sigint, capsys):
    root, _, manifest = drive
    reference = tmp_path / "reference.jsonl"
    assert (
        main(
            [
                "batch",
                str(manifest),
                "--out",
                str(reference),
                "--registrar-factory",
                FACTORY,
                "--no-progress",
            ]
        )
        == 0
    )
    capsys.readouterr()

    resumed = tmp_path / "resumed.jsonl"
    process = _batch_process(manifest, resumed, delay_s=0.05, sigint=sigint)
    deadline = time.monotonic() + SUBPROCESS_TIMEOUT_S
    while _count_lines(resumed) < KILL_AFTER_LINES:
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "the batch subprocess made no progress"
        time.sleep(0.02)
    process.send_signal(kill_signal)
    _, stderr = process.communicate(timeout=SUBPROCESS_TIMEOUT_S)
    if kill_signal == signal.SIGINT:
        assert process.returncode == 130 and "rerun the same command to resume" in stderr
    else:
        assert process.returncode == -signal.SIGKILL
        with open(resumed, "ab") as handle:  # what a kill in the middle of a write leaves behind
            handle.write(b'{"pair_id": "torn')
    finished = len(ResultsFile(resumed).load())
    assert KILL_AFTER_LINES <= finished < NUM_PAIRS

    registrar = FakeRegistrar()
    outcome = run_batch(
        read_manifest(manifest), InProcessBackend(registrar), resumed, progress=False
    )
    assert (outcome.skipped, outcome.written) == (finished, NUM_PAIRS - finished)
    # Only the remaining pairs' scans were encoded (the first of them may share a finished scan).
    assert registrar.encode_calls == NUM_PAIRS - finished + 1
    assert comparable_records(resumed) == comparable_records(reference)
    assert _count_lines(resumed) == NUM_PAIRS


def test_rerun_of_a_finished_job_registers_nothing(drive, tmp_path, capsys):
    _, _, manifest = drive
    out = tmp_path / "results.jsonl"
    arguments = [
        "batch",
        str(manifest),
        "--out",
        str(out),
        "--registrar-factory",
        FACTORY,
        "--no-progress",
    ]
    assert main(arguments) == 0
    first = out.read_bytes()
    assert f"this run: {NUM_PAIRS} pairs in" in capsys.readouterr().out
    assert main(arguments) == 0
    assert out.read_bytes() == first
    summary = capsys.readouterr().out
    assert (
        f"pairs: {NUM_PAIRS} ({NUM_PAIRS} already done before this run, 0 registered now)"
        in summary
    )
    assert "| UGP | 0.000 | 0.000 | 0.000 | 0.000 | 100.0 |" in summary
    assert "this run registered no pairs" in summary


def test_each_scan_of_a_drive_is_encoded_once(drive, tmp_path):
    root, poses, _ = drive
    pairs = sequence_pairs(root, "00", distance=3.0)
    scans = {pair.source for pair in pairs} | {pair.target for pair in pairs}
    assert len(pairs) >= 5 and len(scans) < 2 * len(pairs)  # consecutive pairs share scans
    registrar = FakeRegistrar()
    outcome = run_batch(
        pairs, InProcessBackend(registrar), tmp_path / "results.jsonl", progress=False
    )
    assert registrar.encode_calls == len(scans)
    assert (outcome.encodes, outcome.scans, outcome.written) == (len(scans), len(scans), len(pairs))
    assert outcome.seconds > 0
    assert f"{len(scans)} encodes for {len(scans)} distinct scans (1.00 per scan)" in (
        outcome.throughput()
    )
    records = list(ResultsFile(tmp_path / "results.jsonl").load().values())
    hits = sum(
        record["run"]["source_cache_hit"] + record["run"]["target_cache_hit"] for record in records
    )
    assert hits == 2 * len(pairs) - len(scans)
    assert len(records) == len(pairs)
    for record in records:
        i, j = (int(name) for name in record["pair_id"].split("/")[1].split("-"))
        np.testing.assert_allclose(
            record["gt_transform"], np.linalg.inv(poses[j]) @ poses[i], atol=1e-6
        )
        assert record["registered"] and record["rre"] < 1e-3 and record["rte"] < 1e-3


def test_each_scan_of_a_simulated_drive_is_encoded_once(tmp_path, capsys):
    from ugp_core.data.sequence import SimulationSpec, write_kitti_sequence

    write_kitti_sequence(
        tmp_path, "00", SimulationSpec(num_frames=12, sensor="vlp16", seed=3), progress=False
    )
    pairs = sequence_pairs(tmp_path, "00", distance=1.5)
    scans = {pair.source for pair in pairs} | {pair.target for pair in pairs}
    assert len(pairs) >= 3 and len(scans) == len(pairs) + 1  # a chain: each inner scan in two pairs
    registrar = FakeRegistrar()
    run_batch(pairs, InProcessBackend(registrar), tmp_path / "results.jsonl", progress=False)
    assert registrar.encode_calls == len(scans)
