"""LZF codec of PCD binary_compressed: known streams, round trips, corrupt-stream detection."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ugp_core.io.lzf import lzf_compress, lzf_decompress

SEEDED = settings(max_examples=40, derandomize=True, deadline=None, database=None)


@pytest.mark.parametrize(
    ("stream", "expected"),
    [
        (b"\x02abc", b"abc"),  # one literal run
        (b"\x00a\xa0\x00", b"a" * 8),  # overlapping back-reference, distance 1
        (b"\x01ab\x20\x01", b"abab" + b"a"),  # length 3 from distance 2
        (b"\x00z\xe0\x03\x00", b"z" * 13),  # length code 7 + extra byte 3, +2 -> 12 copies
    ],
)
def test_decompress_known_streams(stream, expected):
    assert lzf_decompress(stream, len(expected)) == expected


# Few distinct symbols so matches (short, long, overlapping, far) are common.
repetitive_bytes = st.lists(
    st.tuples(st.binary(min_size=1, max_size=6), st.integers(1, 80)), max_size=60
).map(lambda parts: b"".join(chunk * repeat for chunk, repeat in parts))


@SEEDED
@given(data=st.one_of(st.binary(max_size=600), repetitive_bytes))
def test_round_trip(data):
    assert lzf_decompress(lzf_compress(data), len(data)) == data


def test_long_and_far_matches_round_trip_and_compress():
    rng = np.random.default_rng(7)
    block = rng.integers(0, 256, 8000, dtype=np.uint8).tobytes()  # reference ~8 KiB back
    data = block + block + bytes(5000) + block[:300] * 3
    compressed = lzf_compress(data)
    assert lzf_decompress(compressed, len(data)) == data
    assert len(compressed) < 0.6 * len(data)


@pytest.mark.parametrize(
    ("stream", "size", "problem"),
    [
        (b"\x05ab", 6, "past the end"),
        (b"\x00a\x20\x05", 4, "before the start"),
        (b"\x00a\xe0", 9, "ends inside"),
        (b"\x00a\xa0", 8, "ends inside"),
        (b"\x02abc", 2, "exceeds"),
        (b"\x02abc", 4, "expected 4"),
    ],
)
def test_corrupt_streams_raise_value_error(stream, size, problem):
    with pytest.raises(ValueError, match=problem):
        lzf_decompress(stream, size)
