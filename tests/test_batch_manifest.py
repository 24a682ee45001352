"""Manifests: every accepted CSV/JSONL spelling of a pair gives the same PairSpec; malformed
rows are refused with the file and line; torn result lines are cut on resume."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ugp_core.batch.manifest import ManifestError, parse_transform, read_manifest
from ugp_core.batch.results import ResultsFile, ResultsFileError

T = np.arange(16, dtype=np.float64).reshape(4, 4) / 7.0


def _write(path, text):
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "name, text",
    [
        ("header.csv", 'source,target,transform\na.bin,b.bin,"' + json.dumps(T.tolist()) + '"\n'),
        ("positional16.csv", "a.bin,b.bin," + ",".join(repr(float(v)) for v in T.ravel()) + "\n"),
        (
            "spaces.csv",
            "# comment\n\na.bin,b.bin," + " ".join(repr(float(v)) for v in T.ravel()) + "\n",
        ),
        (
            "flat.jsonl",
            json.dumps({"source": "a.bin", "target": "b.bin", "transform": T.ravel().tolist()})
            + "\n",
        ),
        (
            "nested.jsonl",
            json.dumps({"source": "a.bin", "target": "b.bin", "transform": T.tolist()}) + "\n",
        ),
    ],
)
def test_spellings_of_one_pair(tmp_path, name, text):
    (pair,) = read_manifest(_write(tmp_path / name, text))
    assert pair.pair_id == "a.bin -> b.bin"
    assert pair.source == str(tmp_path / "a.bin") and pair.target == str(tmp_path / "b.bin")
    np.testing.assert_array_equal(pair.transform, T)


def test_ids_absolute_paths_and_missing_ground_truth(tmp_path):
    text = "id,source,target\nfirst,/data/a.bin,b.bin\n"
    (pair,) = read_manifest(_write(tmp_path / "m.csv", text))
    assert (pair.pair_id, pair.source, pair.transform) == ("first", "/data/a.bin", None)
    (plain,) = read_manifest(_write(tmp_path / "p.csv", "a.bin,b.bin\n"))
    assert plain.transform is None


@pytest.mark.parametrize(
    "name, text, problem",
    [
        ("short.csv", "a.bin,b.bin,1 2 3\n", "16 numbers"),
        ("cells.csv", "a.bin,b.bin,1,2,3\n", "5 cells"),
        ("words.csv", "a.bin,b.bin," + ",".join(["x"] * 16) + "\n", "could not convert"),
        ("dup.csv", "a.bin,b.bin\nc.bin,d.bin\na.bin,b.bin\n", "duplicate pair id"),
        (
            "nan.jsonl",
            json.dumps({"source": "a", "target": "b", "transform": [float("nan")] * 16}) + "\n",
            "non-finite",
        ),
        ("keys.jsonl", json.dumps({"source": "a", "target": "b", "gt": 1}) + "\n", "unknown keys"),
        ("bad.jsonl", "{not json\n", "invalid JSON"),
        ("missing.jsonl", json.dumps({"source": "a"}) + "\n", "target"),
        ("pairs.txt", "a b\n", "expected .csv or .jsonl"),
    ],
)
def test_malformed_rows_name_file_and_line(tmp_path, name, text, problem):
    path = _write(tmp_path / name, text)
    with pytest.raises(ManifestError, match=problem) as error:
        read_manifest(path)
    assert str(path) in str(error.value)


def test_parse_transform_rejects_wrong_sizes():
    with pytest.raises(ValueError):
        parse_transform([1.0] * 12)


def test_a_torn_last_line_is_cut_on_load(tmp_path):
    results = ResultsFile(tmp_path / "r.jsonl")
    results.append({"pair_id": "a", "value": 1})
    results.append({"pair_id": "b", "value": 2})
    with open(results.path, "ab") as handle:
        handle.write(b'{"pair_id": "c", "val')
    assert list(results.load()) == ["a", "b"]
    results.append({"pair_id": "c", "value": 3})
    assert [json.loads(line)["pair_id"] for line in results.path.read_text().splitlines()] == [
        "a",
        "b",
        "c",
    ]


def test_an_unreadable_middle_line_is_refused(tmp_path):
    path = tmp_path / "r.jsonl"
    path.write_text('{"pair_id": "a"}\nnot json\n{"pair_id": "b"}\n')
    with pytest.raises(ResultsFileError, match="r.jsonl:2"):
        ResultsFile(path).load()
    assert path.read_text().count("\n") == 3


def test_done_record_takes_a_registration_to_dict_as_documented():
    from ugp_core.batch.manifest import PairSpec
    from ugp_core.batch.records import done_record
    from ugp_core.pipeline.registration import Attempt, Registration

    truth = np.eye(4)
    truth[0, 3] = 10.0
    registration = Registration(
        transform=truth,
        ok=True,
        confidence=0.9,
        inliers=120,
        num_correspondences=800,
        timings_ms={"total": 5.0},
        estimator="sc2",
        attempts=(Attempt("ransac", 0.2, False, 40.0), Attempt("sc2", 0.9, True, 90.0)),
    )
    record = done_record(PairSpec("a-b", "a.bin", "b.bin", truth), registration.to_dict(), {})
    assert (record["estimator"], record["inliers"], record["registered"]) == ("sc2", 120, True)
    assert record["rre"] == 0.0 and record["rte"] == 0.0
    assert [(a["estimator"], a["ok"]) for a in record["attempts"]] == [
        ("ransac", False),
        ("sc2", True),
    ]
