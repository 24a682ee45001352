"""The text lines of a header at the start of a binary file (PCD and PLY headers)."""

from __future__ import annotations

from collections.abc import Callable, Iterator


def ascii_header_lines(
    data: bytes, bad_header: Callable[[str], Exception]
) -> Iterator[tuple[int, str, int]]:
    """(line number from 1, stripped text, byte offset just past the line) for each line of
    ``data`` in order, split at b"\\n" (a "\\r" before it is stripped with the other whitespace).

    The caller stops at its end-of-header line; the data section after it may be binary, so
    only the lines actually consumed are decoded. A line that is not ASCII raises
    ``bad_header(problem)``.
    """
    position = 0
    line_number = 0
    while position < len(data):
        newline = data.find(b"\n", position)
        end = len(data) if newline < 0 else newline
        raw_line, position = data[position:end], end + 1
        line_number += 1
        try:
            line = raw_line.decode("ascii").strip()
        except UnicodeDecodeError:
            raise bad_header(f"line {line_number} is not ASCII text") from None
        yield line_number, line, min(position, len(data))
