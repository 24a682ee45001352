"""ugp_core.pipeline.heap: freed blocks stay for the next allocation; the limit's setting."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from ugp_core.pipeline import heap

needs_glibc = pytest.mark.skipif(heap._LIBC is None, reason="mallopt is glibc's")

# In a fresh interpreter: allocate, touch and free a 64 MiB block five times; print the minor page
# faults of the last four rounds (the first always faults its pages in).
_FAULTS_PROBE = """
import ctypes, ctypes.util, json, resource, sys
from ugp_core.pipeline import heap
applied = heap.retain_freed_memory()
libc = ctypes.CDLL(ctypes.util.find_library("c"))
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]
size = 64 << 20
faults = []
for _ in range(5):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    block = libc.malloc(size)
    ctypes.memset(block, 1, size)
    libc.free(block)
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
print(json.dumps({"applied": applied, "faults": sum(faults[1:])}))
"""


def _probe(retain_mb: str) -> dict:
    env = os.environ | {heap.RETAIN_ENV: retain_mb}
    result = subprocess.run(
        [sys.executable, "-c", _FAULTS_PROBE], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(result.stdout)


@needs_glibc
def test_a_freed_block_is_reused_without_faulting_its_pages_in_again():
    glibc_default = _probe("0")
    retained = _probe(str(heap.DEFAULT_RETAIN_MB))
    assert glibc_default["applied"] is False and retained["applied"] is True
    # glibc's own thresholds unmap the block at every free: each round faults it in again
    # (16384 pages of 4 KiB; 32 where transparent huge pages back it).
    assert glibc_default["faults"] >= 4 * 32
    assert retained["faults"] * 8 < glibc_default["faults"]


@pytest.mark.parametrize(
    "raw, expected", [("1024", 1024 << 20), ("0", 0), (str(heap.MAX_RETAIN_MB), 2047 << 20)]
)
def test_the_limit_comes_from_the_environment(monkeypatch, raw, expected):
    monkeypatch.setenv(heap.RETAIN_ENV, raw)
    assert heap.retain_limit_bytes() == expected


def test_without_the_variable_the_default_applies(monkeypatch):
    monkeypatch.delenv(heap.RETAIN_ENV, raising=False)
    assert heap.retain_limit_bytes() == heap.DEFAULT_RETAIN_MB << 20


@pytest.mark.parametrize("raw", ["1.5", "lots", "-1", "2048"])
def test_a_bad_limit_names_the_variable_and_what_is_allowed(monkeypatch, raw):
    monkeypatch.setenv(heap.RETAIN_ENV, raw)
    with pytest.raises(ValueError, match=heap.RETAIN_ENV):
        heap.retain_limit_bytes()


def test_a_limit_of_zero_changes_nothing():
    assert heap.retain_freed_memory(0) is False


def test_a_limit_beyond_a_c_int_is_refused():
    with pytest.raises(ValueError, match="limit_bytes"):
        heap.retain_freed_memory(2**31)
