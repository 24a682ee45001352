"""Reliability bins and the ok precision / recall table (ugp_core.evaluation.reliability) on
hand-made records whose answers are known."""

from __future__ import annotations

import pytest

from ugp_core.evaluation.reliability import (
    ok_table,
    ok_tables,
    reliability_bins,
    render_ok_markdown,
)


def record(confidence: float | None, ok: bool | None, registered: bool, condition: str = "UGP"):
    return {"confidence": confidence, "ok": ok, "registered": registered, "condition": condition}


RECORDS = [
    record(0.05, False, False),
    record(0.15, False, True),
    record(0.12, False, False),
    record(0.95, True, True),
    record(1.0, True, True),  # the last bin includes 1.0
    record(0.91, True, False),
    record(None, None, False),  # refused by the pipeline: no confidence, left out
]


def test_reliability_bins_count_and_observe_per_bin():
    bins = reliability_bins(RECORDS, bins=10)
    assert [b.count for b in bins] == [1, 2, 0, 0, 0, 0, 0, 0, 0, 3]
    assert bins[1].mean_confidence == pytest.approx(0.135)
    assert bins[1].observed == pytest.approx(0.5)
    assert bins[9].observed == pytest.approx(2 / 3)
    assert bins[2].mean_confidence is None and bins[2].observed is None
    assert bins[0].low == 0.0 and bins[9].high == 1.0


def test_ok_table_precision_and_recall():
    table = ok_table(RECORDS)
    assert (table.ok_correct, table.ok_wrong, table.not_ok_correct, table.not_ok_wrong) == (
        2,
        1,
        1,
        2,
    )
    assert table.precision == pytest.approx(2 / 3)
    assert table.recall == pytest.approx(2 / 3)
    nothing_ok = ok_table([record(0.1, False, False)])
    assert nothing_ok.precision is None and nothing_ok.recall is None


def test_ok_tables_per_condition_and_markdown():
    records = RECORDS + [record(0.9, True, True, condition="other")]
    tables = ok_tables(records, ["UGP", "other"])
    assert tables["other"].ok_correct == 1 and tables["other"].precision == 1.0
    markdown = render_ok_markdown(tables)
    assert "| UGP | 2 | 1 | 1 | 2 | 66.7 % | 66.7 % |" in markdown
    assert "| other | 1 | 0 | 0 | 0 | 100.0 % | 100.0 % |" in markdown
