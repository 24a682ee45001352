"""Evaluation of registrations against ground truth: the paper's protocols, tables and plots."""

from ugp_core.evaluation.protocols import PROTOCOLS, Condition, Protocol
from ugp_core.evaluation.tables import ResultsTable, build_table, render_markdown, split_result

__all__ = [
    "PROTOCOLS",
    "Condition",
    "Protocol",
    "ResultsTable",
    "build_table",
    "render_markdown",
    "split_result",
]
