"""The eval table, recall curves and per-pair records agree with independent computations on
hand-built cases."""

from __future__ import annotations

import numpy as np
import pytest

from ugp_core.data.pairs import evenly_spaced
from ugp_core.data.registration_pair import RegistrationPair
from ugp_core.evaluation.plots import recall_curve
from ugp_core.evaluation.protocols import Condition
from ugp_core.evaluation.runner import evaluation_record
from ugp_core.evaluation.tables import build_table, render_markdown, split_result
from ugp_core.geometry import make_transform, rotation_from_axis_angle
from ugp_core.pipeline import Registration

# Hand-built split: registered = RRE < 5 and RTE < 2 -> pairs 0 and 3.
RRE = [1.0, 3.0, 6.0, 0.5]
RTE = [0.1, 2.5, 0.2, 0.3]


def _records(rre, rte, condition="UGP", distance=10.0):
    return [
        {"condition": condition, "distance": distance, "rre": a, "rte": b}
        for a, b in zip(rre, rte, strict=True)
    ]


def test_split_result_matches_the_definitions():
    result = split_result(_records(RRE, RTE))
    assert result.num_pairs == 4 and result.num_failed_runs == 0
    assert result.RR == pytest.approx(0.5)
    assert result.RRE == pytest.approx((1.0 + 0.5) / 2) and result.RTE == pytest.approx(
        (0.1 + 0.3) / 2
    )
    assert result.RRE_all == pytest.approx(np.mean(RRE)) and result.RTE_all == pytest.approx(
        np.mean(RTE)
    )


def test_a_pair_without_estimate_is_unregistered_and_left_out_of_the_means():
    records = _records(RRE, RTE) + [
        {"condition": "UGP", "distance": 10.0, "rre": None, "rte": None}
    ]
    result = split_result(records)
    assert result.num_pairs == 5 and result.num_failed_runs == 1
    assert result.RR == pytest.approx(2 / 5)
    assert result.RRE_all == pytest.approx(np.mean(RRE))


def test_nothing_registered_gives_dashes():
    table = build_table(_records([7.0, 8.0], [0.1, 0.1]), ["UGP"], [10.0], "t")
    split = table.rows[0].splits["10"]
    assert split.RR == 0.0 and split.RRE is None and split.RTE is None
    assert "| UGP | -- | -- | 7.500 | 0.100 | 0.0 | 0.0 | n/a | n/a |" in render_markdown(table)


def test_table_rows_mrr_and_markdown():
    records = (
        _records(RRE, RTE, distance=10.0)
        + _records([0.2, 0.4], [0.05, 3.0], distance=20.0)
        + _records([9.0], [0.1], condition="other", distance=10.0)
    )
    for record, ir in zip(records, [0.5, 0.7, 0.1, 0.9, 0.4, 0.2, 0.3], strict=True):
        record["ir"] = ir
    table = build_table(records, ["UGP", "other"], [10.0, 20.0], "Cross-distance")
    ugp, other = table.rows
    assert ugp.mRR == pytest.approx((0.5 + 0.5) / 2)
    assert ugp.IR == pytest.approx(np.mean([0.5, 0.7, 0.1, 0.9, 0.4, 0.2]))
    assert other.mRR == pytest.approx(0.0) and set(other.splits) == {"10"}
    assert any("other: no pairs at 20m" in note for note in table.notes)
    markdown = render_markdown(table)
    assert (
        "| UGP | 0.750 | 0.200 | 2.625 | 0.775 | 50.0 | 0.200 | 0.050 | 0.300 | 1.525 | 50.0 | "
        "50.0 | n/a | 46.7 |" in markdown
    )
    assert table.to_dict()["rows"][0]["splits"]["20"]["RR"] == pytest.approx(0.5)


def test_recall_curve_matches_a_loop():
    rng = np.random.default_rng(7)
    rre = np.abs(rng.normal(0, 4, 200))
    rte = np.abs(rng.normal(0, 1.5, 200))
    rre[:5] = np.inf  # pairs with no estimate
    thresholds = [0.5, 1.0, 2.0, 5.0, 8.0]
    expected_rre = [
        sum(a < t and b < 2.0 for a, b in zip(rre, rte, strict=True)) / 200 for t in thresholds
    ]
    expected_rte = [
        sum(a < 5.0 and b < t for a, b in zip(rre, rte, strict=True)) / 200 for t in thresholds
    ]
    np.testing.assert_allclose(recall_curve(rre, rte, thresholds, "rre"), expected_rre)
    np.testing.assert_allclose(recall_curve(rre, rte, thresholds, "rte"), expected_rte)
    assert np.all(np.diff(recall_curve(rre, rte, thresholds, "rre")) >= 0)


@pytest.mark.parametrize("angle_deg", [0.5, 3.0, 30.0, 170.0])
def test_record_errors_of_a_known_perturbation(angle_deg):
    rng = np.random.default_rng(int(angle_deg * 10))
    gt = make_transform(
        rotation_from_axis_angle(rng.normal(size=3), np.deg2rad(20.0)), rng.normal(size=3) * 5
    )
    axis = rng.normal(size=3)
    offset = np.array([0.3, -0.4, 0.0])  # 0.5 m
    estimate = make_transform(
        rotation_from_axis_angle(axis, np.deg2rad(angle_deg)) @ gt[:3, :3], gt[:3, 3] + offset
    )
    source = rng.uniform(-10, 10, (20, 3))
    moved = source @ gt[:3, :3].T + gt[:3, 3]
    target = moved.copy()
    target[:5] += [1.5, 0.0, 0.0]  # 5 of 20 correspondences off by 1.5 m under the ground truth
    registration = Registration(
        transform=estimate,
        ok=True,
        confidence=1.0,
        inliers=15,
        num_correspondences=20,
        timings_ms={},
        estimator="lgr",
        correspondences=np.hstack([source, target]).astype(np.float32),
    )
    pair = RegistrationPair(
        source.astype(np.float32), target.astype(np.float32), gt, "00", 0, 5, 10.2
    )
    record = evaluation_record("p", Condition("UGP"), 10.0, pair, registration)
    assert record["rre"] == pytest.approx(angle_deg, abs=1e-6)
    assert record["rte"] == pytest.approx(0.5, abs=1e-9)
    assert record["registered"] == (angle_deg < 5.0)
    assert record["ir"] == pytest.approx(15 / 20, abs=1e-6)


def test_evenly_spaced_subsets():
    assert evenly_spaced(5, None) == [0, 1, 2, 3, 4]
    assert evenly_spaced(3, 10) == [0, 1, 2]
    assert evenly_spaced(101, 5) == [0, 25, 50, 75, 100]
