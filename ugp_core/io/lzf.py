"""LZF (liblzf) compression, the codec of PCD ``binary_compressed`` data.

Stream format: a control byte ``c``; ``c < 32`` starts a literal run of ``c + 1`` bytes,
otherwise ``c >> 5`` is the back-reference length code (7 = one extra length byte follows),
``c & 0x1f`` and the next byte form the distance - 1 (13 bits), and the copy length is code + 2.
"""

from __future__ import annotations

from array import array

import numpy as np

_MAX_LITERAL = 32  # control values 0..31
_MAX_DISTANCE = 1 << 13  # 13-bit offset field holds distance - 1
_MIN_MATCH = 3  # shorter references cost more than the literals they replace
_MAX_MATCH = 7 + 255 + 2  # length code 7 plus one extra byte, biased by 2
_SHORT_LENGTH_CODES = 7
# Output bytes resolved per step of the back-reference pass: small enough for its temporaries
# to stay in cache, large enough that the Python loop over segments costs nothing.
_RESOLVE_SEGMENT = 1 << 16


def _step_table() -> bytes:
    """Input bytes a token takes, by its control byte: literal 1 + c + 1, reference 2 or 3."""
    steps = [
        control + 2 if control < _MAX_LITERAL else 3 if control >> 5 == _SHORT_LENGTH_CODES else 2
        for control in range(256)
    ]
    return bytes(steps)


_STEPS = _step_table()


def _token_positions(data: bytes) -> np.ndarray:
    """Offsets of the control bytes of the stream ``data`` -> (T,) int64.

    Each token's size follows from its control byte alone, so the walk is one addition per token
    over a byte-to-step translation of the whole input (C speed); nothing else runs per token.
    Raises ValueError when the last token runs past the end of the input.
    """
    steps = data.translate(_STEPS)
    offsets = array("q")
    append = offsets.append
    position, end = 0, len(data)
    while position < end:
        append(position)
        position += steps[position]
    if position > end:
        last = offsets[-1]
        kind = "literal run" if data[last] < _MAX_LITERAL else "back-reference"
        raise ValueError(
            f"{kind} at input offset {last} runs past the end of the compressed data "
            "(compressed data ends inside a token)"
        )
    return np.frombuffer(offsets, dtype=np.int64)


def lzf_decompress(data: bytes, expected_size: int) -> bytes:
    """Decompress an LZF stream whose output must be exactly ``expected_size`` bytes.

    Vectorised: token offsets from a walk over a translated step table, then every output byte
    is given its source (an input literal byte, or an earlier output byte for a
    back-reference), and back-references are resolved segment by segment. Memory is about 10
    bytes per output byte plus 30 per token, and the output size is checked before any of it
    is allocated.

    Raises ValueError for a corrupt stream (run past the input, reference before the start
    of the output, output longer or shorter than expected).
    """
    buffer = np.frombuffer(data, dtype=np.uint8)
    if buffer.shape[0] == 0:
        if expected_size:
            raise ValueError(f"decompressed to 0 bytes, expected {expected_size}")
        return b""
    tokens = _token_positions(data)
    control = buffer[tokens].astype(np.int64)
    literal = control < _MAX_LITERAL
    code = control >> 5
    long_reference = code == _SHORT_LENGTH_CODES
    after = np.minimum(tokens + 1, buffer.shape[0] - 1)
    extra = np.where(long_reference, buffer[after], 0).astype(np.int64)
    low = buffer[np.minimum(tokens + np.where(long_reference, 2, 1), buffer.shape[0] - 1)]
    lengths = np.where(literal, control + 1, code + extra + 2)
    ends = np.cumsum(lengths)
    total = int(ends[-1])
    if total > expected_size:
        raise ValueError(f"decompressed data exceeds the expected {expected_size} bytes")
    if total != expected_size:
        raise ValueError(f"decompressed to {total} bytes, expected {expected_size}")
    starts = ends - lengths
    distance = ((control & 0x1F) << 8) + low + 1
    early = np.flatnonzero(~literal & (distance > starts))
    if early.size:
        first = int(early[0])
        raise ValueError(
            f"back-reference {int(distance[first])} bytes back at output offset "
            f"{int(starts[first])} points before the start of the data"
        )
    index_type = np.int32 if total < np.iinfo(np.int32).max else np.int64
    # Byte q of token t copies output byte base[t] + (q - start[t]) % period[t]. A literal token
    # points at itself (period longer than the run); a back-reference at the bytes `distance`
    # before it, repeating them when it overlaps itself (distance < length), so chains never
    # run inside one token.
    period = np.where(literal, lengths + 1, distance).astype(index_type)
    base = np.where(literal, starts, starts - distance).astype(index_type)
    token_of = np.repeat(np.arange(tokens.shape[0], dtype=index_type), lengths)
    source = np.arange(total, dtype=index_type)
    source -= starts.astype(index_type)[token_of]
    source %= period[token_of]
    source += base[token_of]
    is_literal = literal[token_of]
    del token_of, period, base
    # Literal payloads appear in the same order in the input and the output.
    payload = np.zeros(buffer.shape[0] + 1, dtype=np.int8)
    literal_tokens = tokens[literal]
    payload[literal_tokens + 1] += 1
    payload[literal_tokens + 1 + lengths[literal]] -= 1
    values = np.zeros(total, dtype=np.uint8)
    values[is_literal] = buffer[np.cumsum(payload[:-1], dtype=np.int8).view(bool)]
    del payload
    _resolve_references(values, source, is_literal)
    return values.tobytes()


def _resolve_references(values: np.ndarray, source: np.ndarray, is_literal: np.ndarray) -> None:
    """Fill ``values`` ((T,) uint8, literal bytes already set) in place: byte q copies byte
    source[q] < q unless is_literal[q].

    Segment by segment in output order: bytes copied from earlier segments (final already) take
    one gather; chains inside a segment are resolved by pointer doubling over that segment
    only, so the rounds are at most log2 of the segment size and the temporaries stay small.
    """
    total = values.shape[0]
    for start in range(0, total, _RESOLVE_SEGMENT):
        stop = min(start + _RESOLVE_SEGMENT, total)
        segment = values[start:stop]
        sources = source[start:stop]
        earlier = sources < start
        segment[earlier] = values[sources[earlier]]
        inside = ~earlier & ~is_literal[start:stop]
        if not inside.any():
            continue
        pointer = np.arange(stop - start, dtype=source.dtype)
        pointer[inside] = sources[inside] - start
        while True:
            hop = pointer[pointer]
            if np.array_equal(hop, pointer):
                break
            pointer = hop
        segment[:] = segment[pointer]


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
