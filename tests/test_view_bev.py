"""`ugp view` draws the registration it reports: the registered overlay is tighter than the
unregistered one (nearest-neighbour distances recomputed here from the transform drawn), and
`ugp batch --views-dir` draws exactly the failed pairs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from helpers.batch_drives import write_manifest, write_synthetic_drive
from helpers.fake_registrar import FACTORY
from ugp_core.cli import main
from ugp_core.geometry import inverse_transform, make_transform, rotation_about_z

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def drive(tmp_path_factory) -> tuple[Path, np.ndarray]:
    root = tmp_path_factory.mktemp("drive")
    return root, write_synthetic_drive(root, num_frames=12, num_points=3000)


def _scan(root: Path, index: int) -> Path:
    return root / "sequences" / "00" / "velodyne" / f"{index:06d}.bin"


def _mean_nn(source: np.ndarray, target: np.ndarray, transform: np.ndarray) -> float:
    moved = source.astype(np.float64) @ transform[:3, :3].T + transform[:3, 3]
    return float(cKDTree(target).query(moved)[0].mean())


def _points(path: Path) -> np.ndarray:
    return np.fromfile(path, dtype=np.float32).reshape(-1, 4)[:, :3]


@pytest.mark.parametrize("mode", ["given-transform", "registrar", "registrar-with-correspondences"])
def test_registered_overlay_is_tighter(drive, tmp_path, mode, capsys):
    root, poses = drive
    source, target = _scan(root, 0), _scan(root, 6)
    gt = inverse_transform(poses[6]) @ poses[0]
    out = tmp_path / "pair.png"
    arguments = ["view", str(source), str(target), "--out", str(out)]
    if mode == "given-transform":
        (tmp_path / "T.json").write_text(
            json.dumps({"transform": gt.tolist(), "note": "a batch record"})
        )
        arguments += ["--transform", str(tmp_path / "T.json")]
    else:
        arguments += ["--registrar-factory", FACTORY]
    if mode.endswith("correspondences"):
        arguments.append("--correspondences")
    assert main(arguments) == 0
    assert out.read_bytes()[:8] == PNG_SIGNATURE
    details = json.loads(out.with_suffix(".json").read_text())
    drawn = np.asarray(details["transform"])
    np.testing.assert_allclose(drawn, gt, atol=1e-4)
    src, tgt = _points(source), _points(target)
    before, after = _mean_nn(src, tgt, np.eye(4)), _mean_nn(src, tgt, drawn)
    assert after < 0.05 < 1.0 < before
    assert details["mean_nn_distance_before_m"] == pytest.approx(before, rel=1e-6)
    assert details["mean_nn_distance_after_m"] == pytest.approx(after, rel=1e-6, abs=1e-6)
    assert "after" in capsys.readouterr().out


def test_a_wrong_transform_is_drawn_as_given(drive, tmp_path):
    root, poses = drive
    source, target = _scan(root, 0), _scan(root, 6)
    wrong = make_transform(rotation_about_z(0.5), np.array([4.0, -3.0, 0.0]))
    (tmp_path / "T.json").write_text(json.dumps(wrong.ravel().tolist()))
    assert (
        main(
            [
                "view",
                str(source),
                str(target),
                "--transform",
                str(tmp_path / "T.json"),
                "--out",
                str(tmp_path / "wrong.png"),
            ]
        )
        == 0
    )
    details = json.loads((tmp_path / "wrong.json").read_text())
    np.testing.assert_allclose(details["transform"], wrong)
    gt = inverse_transform(poses[6]) @ poses[0]
    src, tgt = _points(source), _points(target)
    assert details["mean_nn_distance_after_m"] > _mean_nn(src, tgt, gt)


def test_batch_draws_the_failed_pairs_only(drive, tmp_path, capsys):
    root, poses = drive
    pairs = [
        (str(_scan(root, i)), str(_scan(root, i + 1)), inverse_transform(poses[i + 1]) @ poses[i])
        for i in range(4)
    ]
    off = make_transform(rotation_about_z(0.3), np.zeros(3))
    pairs[2] = (pairs[2][0], pairs[2][1], off @ pairs[2][2])  # a wrong ground truth: RRE ~17 deg
    manifest = write_manifest(tmp_path / "pairs.jsonl", pairs)
    views = tmp_path / "failed"
    assert (
        main(
            [
                "batch",
                str(manifest),
                "--out",
                str(tmp_path / "r.jsonl"),
                "--views-dir",
                str(views),
                "--registrar-factory",
                FACTORY,
                "--no-progress",
            ]
        )
        == 0
    )
    drawn = sorted(views.glob("*.png"))
    assert len(drawn) == 1 and "000002.bin" in drawn[0].name
    assert drawn[0].read_bytes()[:8] == PNG_SIGNATURE
    assert "pictures of 1 failed pairs" in capsys.readouterr().out
