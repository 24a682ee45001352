"""A thread-safe LRU cache of per-scan encodings, bounded by memory.

The encoder sees one cloud at a time (no cross-attention), so a scan's encoding does not depend
on the scan it is matched against. A client registering consecutive pairs (i-1, i), (i, i+1), or a
batch job matching one scan against many, pays for each scan's encoding once.

Keys are a blake2b digest of the scan's float32 point bytes (plus its shape), so the same scan
sent as JSON or as a file maps to the same entry. The bound is the sum of the entries'
`nbytes`. Concurrent requests for a key that is being computed wait for that computation instead
of encoding the same scan twice ("single flight").

One cache belongs to one model: encodings of different models must not share a cache.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

import numpy as np

# 128-bit digests: collisions are out of reach for any realistic number of scans.
MIB = 1024 * 1024  # cache capacities are given in MiB (settings, CLI options)
KEY_DIGEST_BYTES = 16


class SizedEncoding(Protocol):
    """What the cache needs from an encoding: its memory footprint in bytes."""

    @property
    def nbytes(self) -> int: ...


E = TypeVar("E", bound=SizedEncoding)


def points_key(points: np.ndarray) -> str:
    """Cache key of a scan. points: (N, 3) float32 (other float dtypes are converted first).

    Returns a hex blake2b digest of the shape and the C-contiguous float32 bytes.
    """
    array = np.ascontiguousarray(points, dtype=np.float32)
    digest = hashlib.blake2b(digest_size=KEY_DIGEST_BYTES)
    digest.update(np.asarray(array.shape, dtype=np.int64).tobytes())
    digest.update(array.tobytes())
    return digest.hexdigest()


@dataclass(frozen=True)
class CacheStats:
    hits: int  # lookups answered without computing (stored entry, or a computation in flight)
    misses: int  # lookups that computed the encoding
    evictions: int  # entries dropped to respect max_bytes
    entries: int
    bytes: int  # sum of the stored entries' nbytes
    max_bytes: int


class EncodingCache(Generic[E]):
    """LRU map key -> encoding whose stored `nbytes` never exceed `max_bytes`.

    An encoding larger than `max_bytes` is returned but not stored; `max_bytes=0` disables storing.
    """

    def __init__(self, max_bytes: int) -> None:
        if max_bytes < 0:
            raise ValueError(f"max_bytes must be >= 0, got {max_bytes}")
        self._max_bytes = int(max_bytes)
        self._entries: OrderedDict[str, E] = OrderedDict()
        self._pending: dict[str, Future[E]] = {}
        self._bytes = 0
        self._hits = 0
        self._misses = 0
        self._evictions = 0
        self._lock = threading.Lock()

    def get_or_compute(self, key: str, compute: Callable[[], E]) -> tuple[E, bool]:
        """The encoding for `key`, computing it with `compute()` on a miss.

        Returns (encoding, hit). If another thread is computing the same key, waits for its
        result (a hit). If that computation raises, the waiters raise the same exception and
        nothing is stored.
        """
        with self._lock:
            stored = self._entries.get(key)
            if stored is not None:
                self._entries.move_to_end(key)
                self._hits += 1
                return stored, True
            pending = self._pending.get(key)
            if pending is not None:
                self._hits += 1
            else:
                self._misses += 1
                owned: Future[E] = Future()
                self._pending[key] = owned
        if pending is not None:
            return pending.result(), True
        try:
            encoding = compute()
        except BaseException as exc:
            with self._lock:
                del self._pending[key]
            owned.set_exception(exc)
            raise
        with self._lock:
            del self._pending[key]
            self._store(key, encoding)
        owned.set_result(encoding)
        return encoding, False

    def _store(self, key: str, encoding: E) -> None:
        size = int(encoding.nbytes)
        if size > self._max_bytes:
            return
        while self._bytes + size > self._max_bytes:
            _, evicted = self._entries.popitem(last=False)
            self._bytes -= int(evicted.nbytes)
            self._evictions += 1
        self._entries[key] = encoding
        self._bytes += size

    def __contains__(self, key: str) -> bool:
        with self._lock:
            return key in self._entries

    def stats(self) -> CacheStats:
        with self._lock:
            return CacheStats(
                hits=self._hits,
                misses=self._misses,
                evictions=self._evictions,
                entries=len(self._entries),
                bytes=self._bytes,
                max_bytes=self._max_bytes,
            )

    def clear(self) -> None:
        """Drop every stored entry (counters are kept; computations in flight finish normally)."""
        with self._lock:
            self._entries.clear()
            self._bytes = 0
