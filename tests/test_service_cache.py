"""ugp_core.pipeline.cache: keys, the byte bound, LRU order, counters, single flight."""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, seed, settings
from hypothesis import strategies as st

from ugp_core.pipeline.cache import EncodingCache, points_key


@dataclass(frozen=True)
class Blob:
    nbytes: int
    tag: str = ""


def test_key_depends_on_float32_values_only():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(50, 3)).astype(np.float32)
    as_float64 = points.astype(np.float64)
    fortran = np.asfortranarray(points)
    assert points_key(points) == points_key(as_float64) == points_key(fortran)
    moved = points.copy()
    moved[7, 2] = np.nextafter(moved[7, 2], np.float32(np.inf))
    assert points_key(moved) != points_key(points)
    # Same bytes, other shape: a different scan.
    assert points_key(points.reshape(25, 6)) != points_key(points)


def test_lru_evicts_least_recently_used_and_keeps_the_bound():
    cache: EncodingCache[Blob] = EncodingCache(max_bytes=100)
    for key in "abc":
        cache.get_or_compute(key, lambda k=key: Blob(40, k))
    # 'a' was evicted to fit 'c' (3 x 40 > 100).
    assert "a" not in cache and "b" in cache and "c" in cache
    cache.get_or_compute("b", lambda: Blob(40, "b2"))  # touch b: now c is the oldest
    cache.get_or_compute("d", lambda: Blob(40, "d"))
    assert "c" not in cache and "b" in cache and "d" in cache
    stats = cache.stats()
    assert (stats.hits, stats.misses, stats.evictions, stats.entries, stats.bytes) == (
        1,
        4,
        2,
        2,
        80,
    )


def test_hit_returns_the_stored_object_without_computing():
    cache: EncodingCache[Blob] = EncodingCache(max_bytes=100)
    first, hit_first = cache.get_or_compute("k", lambda: Blob(10, "first"))
    second, hit_second = cache.get_or_compute("k", lambda: pytest.fail("computed twice"))
    assert second is first and (hit_first, hit_second) == (False, True)


def test_entry_larger_than_the_bound_is_returned_but_not_stored():
    cache: EncodingCache[Blob] = EncodingCache(max_bytes=100)
    cache.get_or_compute("small", lambda: Blob(60))
    big, hit = cache.get_or_compute("big", lambda: Blob(101))
    assert big.nbytes == 101 and not hit
    assert "big" not in cache and "small" in cache


def test_zero_bound_disables_storing():
    cache: EncodingCache[Blob] = EncodingCache(max_bytes=0)
    cache.get_or_compute("k", lambda: Blob(1))
    cache.get_or_compute("k", lambda: Blob(1))
    assert cache.stats().misses == 2 and cache.stats().entries == 0


@seed(6)
@settings(max_examples=60, deadline=None)
@given(
    bound=st.integers(min_value=0, max_value=500),
    requests=st.lists(st.tuples(st.integers(0, 12), st.integers(0, 200)), max_size=60),
)
def test_stored_bytes_never_exceed_the_bound(bound, requests):
    cache: EncodingCache[Blob] = EncodingCache(max_bytes=bound)
    sizes = {}
    for key_id, size in requests:
        key = str(key_id)
        blob, hit = cache.get_or_compute(key, lambda size=size: Blob(size))
        sizes[key] = blob.nbytes  # the stored blob on a hit, the new one on a miss
        stats = cache.stats()
        assert stats.bytes <= bound
        stored = [k for k in sizes if k in cache]
        assert stats.bytes == sum(sizes[k] for k in stored) and stats.entries == len(stored)
    stats = cache.stats()
    assert stats.hits + stats.misses == len(requests)


def test_concurrent_requests_for_one_key_compute_once():
    cache: EncodingCache[Blob] = EncodingCache(max_bytes=1000)
    started, release = threading.Event(), threading.Event()
    calls = []

    def slow_compute() -> Blob:
        calls.append(1)
        started.set()
        release.wait(timeout=5)
        return Blob(10, "shared")

    results = []
    threads = [
        threading.Thread(target=lambda: results.append(cache.get_or_compute("k", slow_compute)))
        for _ in range(6)
    ]
    threads[0].start()
    assert started.wait(timeout=5)
    for thread in threads[1:]:
        thread.start()
    while cache.stats().hits < 5:  # every other thread is waiting on the computation in flight
        threading.Event().wait(0.001)
    release.set()
    for thread in threads:
        thread.join(timeout=5)
    assert len(calls) == 1
    assert len({id(blob) for blob, _ in results}) == 1
    assert sorted(hit for _, hit in results) == [False] + [True] * 5


def test_failed_computation_reaches_the_waiters_and_is_not_stored():
    cache: EncodingCache[Blob] = EncodingCache(max_bytes=1000)
    started, release = threading.Event(), threading.Event()

    def failing() -> Blob:
        started.set()
        release.wait(timeout=5)
        raise ValueError("degenerate scan")

    errors = []

    def call() -> None:
        try:
            cache.get_or_compute("k", failing)
        except ValueError as exc:
            errors.append(str(exc))

    owner = threading.Thread(target=call)
    owner.start()
    assert started.wait(timeout=5)
    waiter = threading.Thread(target=call)
    waiter.start()
    while cache.stats().hits < 1:
        threading.Event().wait(0.001)
    release.set()
    owner.join(timeout=5)
    waiter.join(timeout=5)
    assert errors == ["degenerate scan", "degenerate scan"]
    assert "k" not in cache
    value, hit = cache.get_or_compute("k", lambda: Blob(5))
    assert value.nbytes == 5 and not hit
