"""Vectorised reading of whitespace-separated number tables (PCD and PLY ascii data sections).

The data block is scanned once with numpy: which bytes start a token, which line each token is
on, and all numbers at once through numpy's C text parser. No Python loop runs per row or per
value, so a 20 MB table takes well under a second.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

_WHITESPACE = np.zeros(256, dtype=bool)
_WHITESPACE[[9, 10, 11, 12, 13, 32]] = True
_NEWLINE = 10
# numpy's text parser stops at the first unparsable token with this DeprecationWarning (newer
# numpy raises ValueError); both show up as fewer values than tokens, which the callers report.
warnings.filterwarnings(
    "ignore", message="string or file could not be read to its end", category=DeprecationWarning
)


@dataclass(frozen=True)
class TextRows:
    """The non-empty lines of a text block.

    tokens: (R,) int64 whitespace-separated tokens on each non-empty line, in order;
    starts, ends: (R,) int64 byte offsets of each such line in the block (end exclusive).
    """

    tokens: np.ndarray
    starts: np.ndarray
    ends: np.ndarray

    def __len__(self) -> int:
        return int(self.tokens.shape[0])


def text_rows(block: bytes) -> TextRows:
    """Token counts and byte spans of the non-empty lines of ``block`` (split at b"\\n")."""
    buffer = np.frombuffer(block, dtype=np.uint8)
    space = _WHITESPACE[buffer]
    token_starts = np.flatnonzero(~space & np.concatenate(([True], space[:-1])))
    newlines = np.flatnonzero(buffer == _NEWLINE)
    del space
    line_starts = np.concatenate(([0], newlines + 1))
    line_ends = np.concatenate((newlines, [buffer.shape[0]]))
    counts = np.bincount(np.searchsorted(newlines, token_starts), minlength=line_starts.shape[0])
    filled = counts > 0
    return TextRows(counts[filled], line_starts[filled], line_ends[filled])


def parse_numbers(block: bytes, expected: int) -> np.ndarray | None:
    """All numbers of ``block`` as (expected,) float64, or None when any token is not a number
    (the parse then yields a different count than the ``expected`` tokens)."""
    try:
        values = np.fromstring(block, dtype=np.float64, sep=" ")
    except ValueError:
        return None
    return values if values.shape[0] == expected else None
