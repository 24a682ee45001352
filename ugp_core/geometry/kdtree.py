"""The KD-tree every neighbour query of preprocessing, refinement and scoring runs on (pykdtree).

    tree = KDTree(points)                                  # points (N, 3), kept as float64
    distances, indices = tree.query(queries, k=8, distance_upper_bound=1.5)  # (M, 8) each

pykdtree rather than scipy's cKDTree: the same exact k-nearest search (same neighbours on the
pyramid's queries, tests/test_geometry_kdtree.py), but a 1 ms import where `import scipy.spatial`
takes 0.27-0.29 s of Python under the GIL (scipy 1.17, idle 2-core VM), which sat on the critical
path of every one-shot `ugp register` (bench/bench_startup.py, README "Speed").
"""

from __future__ import annotations

import os
import threading
from typing import Any

import numpy as np

from ugp_core.cpus import available_cpus

# pykdtree's default leaf size: on the pyramid's queries of the sample target (k = 17-56 within
# 4.25 voxels, one thread) 16 took 122 ms against 128 for 32.
LEAF_SIZE = 16
# Below this many queries a thread of its own costs more than it saves.
MIN_QUERIES_PER_THREAD = 2000


def _load_pykdtree() -> type:
    """pykdtree's tree class, its OpenMP runtime held to one thread.

    pykdtree's wheels bundle their own GNU OpenMP runtime, which reads OMP_NUM_THREADS once, when
    it loads. With one thread it never starts a thread pool, and that is what keeps a process
    forkable after a query: a pool does not survive fork(), so the child's next query would wait
    forever for threads it does not have (training's DataLoader forks; so do users'
    multiprocessing pools). Nor do idle OpenMP threads spin beside onnxruntime's. KDTree.query
    spreads a large query over threads of its own instead, made per call. The variable is
    restored at once, so libraries loaded later (torch's own OpenMP runtime) read the caller's
    value; this runs at import, before the pipeline starts threads."""
    saved = os.environ.get("OMP_NUM_THREADS")
    os.environ["OMP_NUM_THREADS"] = "1"
    try:
        from pykdtree.kdtree import KDTree as PyKDTree
    finally:
        if saved is None:
            del os.environ["OMP_NUM_THREADS"]
        else:
            os.environ["OMP_NUM_THREADS"] = saved
    return PyKDTree


_PyKDTree = _load_pykdtree()


class KDTree:
    """Exact k-nearest-neighbour search over points (N, 3), N >= 0, with scipy cKDTree's
    conventions: indices are int64, and a neighbour that does not exist (fewer than k points, or
    none closer than distance_upper_bound) is index N at distance inf.

    Attributes: data (N, 3) float64 C-contiguous (the points, a copy unless they already were
    such an array), n (N)."""

    def __init__(self, points: np.ndarray, leaf_size: int = LEAF_SIZE):
        data = np.ascontiguousarray(points, dtype=np.float64)
        if data.ndim != 2 or data.shape[1] != 3:
            raise ValueError(f"points must have shape (N, 3), got {data.shape}")
        self.data = data
        self.n = len(data)
        self._tree = _PyKDTree(data, leafsize=leaf_size) if self.n else None

    def query(
        self, queries: np.ndarray, k: int = 1, distance_upper_bound: float = np.inf
    ) -> tuple[np.ndarray, np.ndarray]:
        """The k nearest points of each query, nearest first, strictly closer than
        distance_upper_bound (metres).

        queries: (M, 3) float. Returns distances (M, k) float64 and indices (M, k) int64 into
        data, or (M,) each for k = 1; missing neighbours are index n at distance inf."""
        if k < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        queries = np.ascontiguousarray(queries, dtype=np.float64)
        if queries.ndim != 2 or queries.shape[1] != 3:
            raise ValueError(f"queries must have shape (M, 3), got {queries.shape}")
        shape = (len(queries),) if k == 1 else (len(queries), k)
        if self._tree is None or len(queries) == 0:
            return np.full(shape, np.inf), np.full(shape, self.n, dtype=np.int64)
        bound = None if distance_upper_bound == np.inf else float(distance_upper_bound)
        parts = min(available_cpus(), len(queries) // MIN_QUERIES_PER_THREAD)
        distances, indices = _query_in_parallel(self._tree, queries, k, bound, max(parts, 1))
        indices = indices.astype(np.int64)
        if k > self.n:
            # pykdtree marks the places past its last point with its index type's maximum at
            # sqrt(DBL_MAX), not with n at inf (as it marks those beyond the bound).
            beyond = indices > self.n
            indices[beyond], distances[beyond] = self.n, np.inf
        return distances.reshape(shape), indices.reshape(shape)


def _query_in_parallel(
    tree: Any, queries: np.ndarray, k: int, bound: float | None, parts: int
) -> tuple[np.ndarray, np.ndarray]:
    """pykdtree `tree`'s query over `parts` contiguous slices of queries (M, 3) float64, one per
    thread (it releases the GIL), concatenated. The threads are made per call, not kept in a
    pool: a pool's threads would not survive a fork either, and a thread costs ~0.1 ms against
    the milliseconds of MIN_QUERIES_PER_THREAD queries."""
    if parts == 1:
        return tree.query(queries, k=k, distance_upper_bound=bound)
    chunks = np.array_split(queries, parts)
    results: list[tuple[np.ndarray, np.ndarray] | BaseException | None] = [None] * parts

    def run(i: int) -> None:
        try:
            results[i] = tree.query(chunks[i], k=k, distance_upper_bound=bound)
        except BaseException as exc:  # re-raised on the calling thread
            results[i] = exc

    threads = [threading.Thread(target=run, args=(i,)) for i in range(1, parts)]
    for thread in threads:
        thread.start()
    run(0)
    for thread in threads:
        thread.join()
    done = []
    for result in results:
        if isinstance(result, BaseException):
            raise result
        assert result is not None
        done.append(result)
    return np.concatenate([d for d, _ in done]), np.concatenate([i for _, i in done])
