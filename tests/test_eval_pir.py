"""PIR in evaluation records: a registration's superpoint matches scored on the encodings'
patches."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from ugp_core.evaluation.runner import superpoint_match_pir
from ugp_core.pipeline.encoding import Encoding

PATCH = 4  # points per patch


def _encoding(points: np.ndarray) -> Encoding:
    """Encoding whose superpoint i owns fine points [PATCH*i, PATCH*(i+1)); the last patch is
    padded."""
    num_nodes = len(points) // PATCH
    knn = np.arange(num_nodes * PATCH, dtype=np.int64).reshape(num_nodes, PATCH)
    masks = np.ones_like(knn, dtype=bool)
    knn[-1, -1], masks[-1, -1] = len(points), False  # one padding entry (reads the zero row)
    return Encoding(
        superpoints=points.reshape(num_nodes, PATCH, 3).mean(axis=1).astype(np.float32),
        superpoint_features=np.full((num_nodes, 2), np.sqrt(0.5), np.float32),
        fine_points=points.astype(np.float32),
        fine_features=np.zeros((len(points), 2), np.float32),
        node_masks=np.ones(num_nodes, bool),
        knn_indices=knn,
        knn_masks=masks,
    )


def test_pir_counts_matches_whose_patches_meet_under_the_ground_truth():
    rng = np.random.default_rng(0)
    # Five patches 10 m apart, each a 0.2 m cluster; the target is the source moved by T.
    centres = np.repeat(np.arange(5)[:, None] * np.array([[10.0, 0.0, 0.0]]), PATCH, axis=0)
    source_points = centres + rng.uniform(-0.1, 0.1, centres.shape)
    transform = np.eye(4)
    transform[:3, 3] = [3.0, -2.0, 0.5]
    source, target = _encoding(source_points), _encoding(source_points + transform[:3, 3])
    right = np.array([[0, 0], [1, 1], [4, 4]])  # patch 4 includes the padding entry
    wrong = np.array([[0, 1], [2, 4]])  # 10 m and 20 m apart after T
    registration = SimpleNamespace(superpoint_matches=np.concatenate([right, wrong]))
    assert superpoint_match_pir(source, target, registration, transform) == 3 / 5
    # Under a ground truth 1 m off, no patch pair comes within 0.6 m.
    off = transform.copy()
    off[0, 3] += 1.0
    assert superpoint_match_pir(source, target, registration, off) == 0.0


def test_pir_is_none_without_matches_or_patches():
    encoding = _encoding(np.arange(24, dtype=np.float64).reshape(8, 3))
    assert (
        superpoint_match_pir(
            encoding, encoding, SimpleNamespace(superpoint_matches=None), np.eye(4)
        )
        is None
    )
    matches = SimpleNamespace(superpoint_matches=np.zeros((1, 2), np.int64))
    assert superpoint_match_pir(object(), encoding, matches, np.eye(4)) is None
