"""`ugp eval` presets on synthetic drives with the fake registrar: tables, plots, encode-once,
resume, sensors, corruptions, estimators."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from helpers.batch_drives import write_synthetic_drive
from helpers.fake_registrar import FACTORY, FakeRegistrar
from ugp_core.cli import main
from ugp_core.commands.eval import PROTOCOL_NAMES
from ugp_core.data.augment import REAL_SCAN_VARIANTS, thin_like_real_scan
from ugp_core.evaluation.datasets import open_test_data
from ugp_core.evaluation.protocols import PROTOCOLS
from ugp_core.evaluation.runner import EvaluationConfig, ProtocolEvaluation

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def sensors_root(tmp_path_factory) -> Path:
    """A `ugp dataset`-like folder: one KITTI-layout root per sensor."""
    root = tmp_path_factory.mktemp("sim")
    write_synthetic_drive(root / "hdl64", num_frames=31, seed=1, sensor="hdl64")
    write_synthetic_drive(root / "hdl32", num_frames=31, seed=2, sensor="hdl32")
    return root


def _evaluate(
    protocol: str, root: Path, registrar: FakeRegistrar, out: Path, **config
) -> list[dict]:
    evaluation = ProtocolEvaluation(
        registrar, PROTOCOLS[protocol], open_test_data(root), EvaluationConfig(**config)
    )
    return evaluation.run(out, progress=False)


def test_cross_sensor_cli_writes_table_json_and_plots(sensors_root, tmp_path, capsys):
    out = tmp_path / "eval"
    code = main(
        [
            "eval",
            "--data",
            str(sensors_root),
            "--protocol",
            "cross-sensor",
            "--distances",
            "10",
            "20",
            "--registrar-factory",
            FACTORY,
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "| test on hdl64 | 0.000 | 0.000 | 0.000 | 0.000 | 100.0 |" in printed
    table = json.loads((out / "table.json").read_text())
    assert [row["label"] for row in table["rows"]] == ["test on hdl64", "test on hdl32"]
    pairs = [json.loads(line) for line in (out / "pairs.jsonl").read_text().splitlines()]
    for row in table["rows"]:
        for split, result in row["splits"].items():
            mine = [
                p for p in pairs if p["condition"] == row["label"] and p["distance"] == float(split)
            ]
            assert result["num_pairs"] == len(mine) > 0
            assert result["RR"] == 1.0 and result["IR"] == pytest.approx(1.0)
    assert {p["sequence"] for p in pairs} == {"00"}
    assert {p["pair_id"].split("/")[1] for p in pairs} == {"hdl64", "hdl32"}
    for name in (
        "recall_vs_rre.png",
        "recall_vs_rte.png",
        "error_histograms.png",
        "reliability.png",
    ):
        assert (out / name).read_bytes()[:8] == PNG_SIGNATURE
    assert "PIR: n/a" in (out / "table.md").read_text()
    # The fake registers every pair exactly, with confidence 1.0 and ok: all ok and correct.
    for row in table["rows"]:
        ok = table["ok"][row["label"]]
        mine = [p for p in pairs if p["condition"] == row["label"]]
        assert ok["ok_correct"] == len(mine) and ok["ok_wrong"] == 0
        assert ok["ok_precision"] == ok["ok_recall"] == 1.0
    assert "| test on hdl64 |" in (out / "table.md").read_text().split("## ok")[1]


def test_an_ambiguous_folder_needs_a_sensor(sensors_root, tmp_path, capsys):
    arguments = [
        "eval",
        "--data",
        str(sensors_root),
        "--protocol",
        "cross-distance",
        "--distances",
        "10",
        "--registrar-factory",
        FACTORY,
        "--out",
        str(tmp_path),
        "--no-progress",
    ]
    assert main(arguments) == 2
    assert "choose one with --sensor" in capsys.readouterr().err
    assert main(arguments + ["--sensor", "hdl32"]) == 0


def test_a_rerun_says_it_keeps_the_finished_records(sensors_root, tmp_path, capsys):
    arguments = [
        "eval",
        "--data",
        str(sensors_root),
        "--sensor",
        "hdl32",
        "--protocol",
        "cross-distance",
        "--distances",
        "10",
        "--registrar-factory",
        FACTORY,
        "--out",
        str(tmp_path),
        "--no-progress",
    ]
    assert main(arguments) == 0
    assert "resuming" not in capsys.readouterr().err
    finished = (tmp_path / "pairs.jsonl").read_bytes().count(b"\n")
    assert main(arguments) == 0
    assert f"resuming onto {finished} finished records" in capsys.readouterr().err


def test_cross_distance_encodes_each_scan_once_and_resumes(sensors_root, tmp_path):
    root = sensors_root / "hdl64"
    registrar = FakeRegistrar()
    records = _evaluate(
        "cross-distance",
        root,
        registrar,
        tmp_path / "pairs.jsonl",
        distances=(10.0, 20.0, 30.0, 40.0),
    )
    frames = {
        (r["sequence"], index) for r in records for index in (r["source_index"], r["target_index"])
    }
    assert {r["distance"] for r in records} == {10.0, 20.0, 30.0, 40.0}
    assert registrar.encode_calls == len(frames) < 2 * len(records)
    assert all(r["registered"] and r["pair_distance"] >= r["distance"] for r in records)

    again = FakeRegistrar()
    assert (
        _evaluate(
            "cross-distance",
            root,
            again,
            tmp_path / "pairs.jsonl",
            distances=(10.0, 20.0, 30.0, 40.0),
        )
        == records
    )
    assert again.encode_calls == 0


def test_noise_levels_are_applied_and_grow_the_errors(sensors_root, tmp_path):
    records = _evaluate(
        "noise", sensors_root / "hdl64", FakeRegistrar(), tmp_path / "p.jsonl", distances=(10.0,)
    )
    mean_rte = {}
    for condition in PROTOCOLS["noise"].conditions:
        chosen = [r for r in records if r["condition"] == condition.label]
        assert chosen and all(r["registered"] for r in chosen)
        mean_rte[condition.variant.noise_sigma] = np.mean([r["rte"] for r in chosen])
    assert 0.0 < mean_rte[0.01] < mean_rte[0.03] < mean_rte[0.05]


def test_sparse_samples_5000_points(tmp_path):
    write_synthetic_drive(tmp_path / "dense", num_frames=16, num_points=6000)
    records = _evaluate(
        "sparse",
        tmp_path / "dense",
        FakeRegistrar(),
        tmp_path / "p.jsonl",
        distances=(10.0,),
        max_pairs=1,
    )
    assert len(records) == 1 and records[0]["num_correspondences"] == 5000


def test_real_scan_thinning_keeps_a_keyframe_share_and_loses_the_far_field(tmp_path):
    write_synthetic_drive(tmp_path / "dense", num_frames=16, num_points=6000)
    records = _evaluate(
        "real-scan", tmp_path / "dense", FakeRegistrar(), tmp_path / "p.jsonl", distances=(10.0,)
    )
    kept = {
        c.label: [r["num_correspondences"] for r in records if r["condition"] == c.label]
        for c in PROTOCOLS["real-scan"].conditions
    }
    keyframe, far = kept["UGP keyframe"], kept["UGP keyframe-far-falloff"]
    assert keyframe and far and len(keyframe) == len(far)
    assert all(0.12 * 6000 < n < 0.28 * 6000 for n in keyframe)  # 20 % of the returns
    assert np.mean(far) < 0.9 * np.mean(keyframe)


def test_thinning_drops_the_near_returns_and_thins_with_range():
    rng = np.random.default_rng(0)
    ranges = np.linspace(0.0, 60.0, 60_000)
    points = np.column_stack([ranges, np.zeros_like(ranges), np.zeros_like(ranges)])
    kept = thin_like_real_scan(points, REAL_SCAN_VARIANTS["keyframe-far-falloff"], rng)
    kept_ranges = kept[:, 0]
    assert kept_ranges.min() >= 4.0
    near = ((kept_ranges >= 4) & (kept_ranges < 8)).sum() / ((ranges >= 4) & (ranges < 8)).sum()
    far = ((kept_ranges >= 30) & (kept_ranges < 40)).sum() / ((ranges >= 30) & (ranges < 40)).sum()
    assert 0.17 < near < 0.23 and far < 0.01  # exp(-(22 / 14)^2) * 0.2 = 0.017 at 30 m


def test_protocol_names_of_the_cli_are_the_protocols():
    assert PROTOCOL_NAMES == tuple(PROTOCOLS)


class RefineRecorder(FakeRegistrar):
    """Records the refine flag of every match."""

    def __init__(self) -> None:
        super().__init__()
        self.refine_flags: list[bool] = []

    def match(
        self,
        source,
        target,
        estimator="ransac",
        return_correspondences=False,
        refine=True,
        fallback=True,
    ):
        self.refine_flags.append(refine)
        return super().match(source, target, estimator, return_correspondences)


def test_estimator_protocol_passes_each_estimator_with_and_without_refinement(
    sensors_root, tmp_path
):
    registrar = RefineRecorder()
    records = _evaluate(
        "estimator",
        sensors_root / "hdl32",
        registrar,
        tmp_path / "p.jsonl",
        distances=(10.0,),
        max_pairs=2,
    )
    estimators = [("LGR", "lgr"), ("RANSAC", "ransac"), ("SC2", "sc2")]
    expected = [(f"UGP+{name}", code) for name, code in estimators for _ in range(2)]
    expected += [(f"UGP+{name}, no ICP", code) for name, code in estimators for _ in range(2)]
    assert [(r["condition"], r["estimator"]) for r in records] == expected
    assert registrar.refine_flags == [True] * 6 + [False] * 6
