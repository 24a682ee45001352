"""The C heap between encoder runs: keep freed blocks for the next cloud, or hand them back.

An encoder run allocates tensors of tens to hundreds of MB (the M x M x 64 geometric embedding is
63 MB at M = 495 superpoints) and frees them when it ends. glibc serves every block above its
mmap threshold (128 KiB, rising to at most 32 MiB as blocks are freed) from a fresh mapping that
free() unmaps, so the next run takes a page fault on every 4 KiB page again: 45k faults per run
of a 100k-point scan, measured. retain_freed_memory raises the mmap and trim thresholds so that
such blocks come from the heap and stay there for the next run. Measured on a 2-core VM, in one
process, hdl64 scans at 10 m (`python -m bench.bench_peers --data data/sim/hdl64 --distances 10
--max-pairs 6 --peers kiss`): median cold pair 1.034 -> 0.715 s, KISS-Matcher 0.758 / 0.742 s in
the same runs. A process that must give memory back between requests (the service) calls
trim_heap once it falls idle (service.memory.IdleRelease).
"""

from __future__ import annotations

import ctypes
import os
from collections.abc import Callable

RETAIN_ENV = "UGP_HEAP_RETAIN_MB"  # 0: keep glibc's own thresholds
DEFAULT_RETAIN_MB = 1024
MAX_RETAIN_MB = 2047  # mallopt takes a C int
# mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3


def _libc() -> ctypes.CDLL | None:
    """glibc, or None where the C library is another (musl, macOS): the process's own symbols
    (CDLL(None), no library search), which hold glibc's mallopt and malloc_trim when linked
    against it."""
    libc = ctypes.CDLL(None)
    if not hasattr(libc, "mallopt") or not hasattr(libc, "malloc_trim"):
        return None
    return libc


_LIBC = _libc()


def trim_heap() -> None:
    """malloc_trim(0): return the heap's free pages to the OS (a no-op without glibc). ctypes drops
    the GIL for the call, so a trim on a pool thread does not hold up other threads."""
    if _LIBC is not None:
        _LIBC.malloc_trim(0)


def retain_limit_bytes() -> int:
    """The limit retain_freed_memory applies: $UGP_HEAP_RETAIN_MB, else DEFAULT_RETAIN_MB."""
    raw = os.environ.get(RETAIN_ENV, str(DEFAULT_RETAIN_MB))
    try:
        megabytes = int(raw)
    except ValueError:
        raise ValueError(f"{RETAIN_ENV}={raw!r} is not a whole number of MB") from None
    if not 0 <= megabytes <= MAX_RETAIN_MB:
        raise ValueError(
            f"{RETAIN_ENV}={raw!r} must be 0 (glibc's own thresholds) to {MAX_RETAIN_MB}"
        )
    return megabytes << 20


def retain_freed_memory(limit_bytes: int | None = None) -> bool:
    """Serve blocks below `limit_bytes` from the heap and keep up to `limit_bytes` of freed heap
    in the process (None: retain_limit_bytes()). Process-wide and idempotent. Returns whether
    glibc took the setting (False without glibc, or for a limit of 0)."""
    limit = retain_limit_bytes() if limit_bytes is None else int(limit_bytes)
    if not 0 <= limit < 2**31:
        raise ValueError(f"limit_bytes must be in [0, 2**31), got {limit}")
    if _LIBC is None or limit == 0:
        return False
    mallopt: Callable[[int, int], int] = _LIBC.mallopt
    return bool(mallopt(_M_MMAP_THRESHOLD, limit)) and bool(mallopt(_M_TRIM_THRESHOLD, limit))
