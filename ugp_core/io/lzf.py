"""LZF (liblzf) compression, the codec of PCD ``binary_compressed`` data.

Stream format: a control byte ``c``; ``c < 32`` starts a literal run of ``c + 1`` bytes,
otherwise ``c >> 5`` is the back-reference length code (7 = one extra length byte follows),
``c & 0x1f`` and the next byte form the distance - 1 (13 bits), and the copy length is code + 2.
"""

from __future__ import annotations

import numpy as np

_MAX_LITERAL = 32  # control values 0..31
_MAX_DISTANCE = 1 << 13  # 13-bit offset field holds distance - 1
_MIN_MATCH = 3  # shorter references cost more than the literals they replace
_MAX_MATCH = 7 + 255 + 2  # length code 7 plus one extra byte, biased by 2
_SHORT_LENGTH_CODES = 7


def lzf_decompress(data: bytes, expected_size: int) -> bytes:
    """Decompress an LZF stream whose output must be exactly ``expected_size`` bytes.

    Raises ValueError for a corrupt stream (run past the input, reference before the start
    of the output, output longer or shorter than expected).
    """
    out = bytearray()
    position = 0
    end = len(data)
    while position < end:
        control = data[position]
        position += 1
        if control < _MAX_LITERAL:
            run = control + 1
            if position + run > end:
                raise ValueError(
                    f"literal run of {run} bytes at input offset {position - 1} "
                    "runs past the end of the compressed data"
                )
            out += data[position : position + run]
            position += run
        else:
            length = control >> 5
            if length == _SHORT_LENGTH_CODES:
                if position >= end:
                    raise ValueError("compressed data ends inside a back-reference")
                length += data[position]
                position += 1
            if position >= end:
                raise ValueError("compressed data ends inside a back-reference")
            distance = ((control & 0x1F) << 8) + data[position] + 1
            position += 1
            length += 2
            start = len(out) - distance
            if start < 0:
                raise ValueError(
                    f"back-reference {distance} bytes back at output offset "
                    f"{len(out)} points before the start of the data"
                )
            if distance >= length:
                out += out[start : start + length]
            else:
                # Overlapping copy: the last `distance` bytes repeat.
                pattern = out[start:]
                out += (pattern * (length // distance + 1))[:length]
        if len(out) > expected_size:
            raise ValueError(f"decompressed data exceeds the expected {expected_size} bytes")
    if len(out) != expected_size:
        raise ValueError(f"decompressed to {len(out)} bytes, expected {expected_size}")
    return bytes(out)


def _previous_occurrences(buffer: np.ndarray) -> np.ndarray:
    """For each position i, the latest j < i with the same 3 bytes starting there, else -1.

    buffer: (n,) uint8 with n >= 3. Returns (n - 2,) int64. A stable sort keeps equal keys in
    position order, so each key's predecessor in sorted order is its latest earlier occurrence.
    """
    keys = (
        (buffer[:-2].astype(np.int32) << 16)
        | (buffer[1:-1].astype(np.int32) << 8)
        | buffer[2:].astype(np.int32)
    )
    order = np.argsort(keys, kind="stable")
    same = keys[order[1:]] == keys[order[:-1]]
    previous = np.full(keys.shape[0], -1, dtype=np.int64)
    previous[order[1:][same]] = order[:-1][same]
    return previous


def _emit_literals(out: bytearray, data: bytes, start: int, stop: int) -> None:
    for chunk in range(start, stop, _MAX_LITERAL):
        piece = data[chunk : min(chunk + _MAX_LITERAL, stop)]
        out.append(len(piece) - 1)
        out += piece


def _emit_reference(out: bytearray, distance: int, length: int) -> None:
    offset = distance - 1
    code = length - 2
    if code < _SHORT_LENGTH_CODES:
        out.append((code << 5) | (offset >> 8))
    else:
        out.append((_SHORT_LENGTH_CODES << 5) | (offset >> 8))
        out.append(code - _SHORT_LENGTH_CODES)
    out.append(offset & 0xFF)


def lzf_compress(data: bytes) -> bytes:
    """Compress ``data`` into a standard LZF stream (decodable by liblzf / PCL / Open3D).

    Greedy parse: at each position the nearest earlier occurrence of the next 3 bytes (found
    for all positions at once with numpy) is extended as far as it matches. The Python loop
    runs once per emitted token rather than once per input byte.
    """
    n = len(data)
    out = bytearray()
    if n < _MIN_MATCH:
        _emit_literals(out, data, 0, n)
        return bytes(out)
    buffer = np.frombuffer(data, dtype=np.uint8)
    previous = _previous_occurrences(buffer)
    positions = np.arange(previous.shape[0])
    usable = (previous >= 0) & (positions - previous <= _MAX_DISTANCE)
    # next_match[i]: first usable match position >= i (n when none is left).
    candidates = np.flatnonzero(usable)
    next_match = np.full(n + 1, n, dtype=np.int64)
    next_match[candidates] = candidates
    next_match = np.minimum.accumulate(next_match[::-1])[::-1]

    literal_start = 0
    position = int(next_match[0])
    while position < n:
        source = int(previous[position])
        limit = min(_MAX_MATCH, n - position)
        mismatch = np.flatnonzero(
            buffer[position : position + limit] != buffer[source : source + limit]
        )
        length = int(mismatch[0]) if mismatch.size else limit
        _emit_literals(out, data, literal_start, position)
        _emit_reference(out, position - source, length)
        literal_start = position + length
        position = int(next_match[literal_start]) if literal_start < n else n
    _emit_literals(out, data, literal_start, n)
    return bytes(out)
