"""Superpoint matching: planted matches are found, masks are honoured, scores are as defined."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ugp_core.matching import superpoint_correspondences

SETTINGS = settings(derandomize=True, max_examples=40, deadline=None)


def unit(x):
    return x / np.linalg.norm(x, axis=1, keepdims=True)


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(2, 60), extra=st.integers(0, 40))
def test_finds_planted_matches(seed, m, extra):
    """Target = a permutation of the source features (plus small noise) and unrelated extras:
    the top-m pairs are exactly the planted ones."""
    rng = np.random.default_rng(seed)
    src = unit(rng.normal(size=(m, 32))).astype(np.float32)
    perm = rng.permutation(m + extra)
    tgt = unit(rng.normal(size=(m + extra, 32)))
    tgt[perm[:m]] = unit(src + rng.normal(scale=0.01, size=src.shape))
    src_idx, tgt_idx, scores = superpoint_correspondences(
        src, tgt.astype(np.float32), num_correspondences=m
    )
    assert src_idx.dtype == np.int64 and tgt_idx.dtype == np.int64 and scores.dtype == np.float32
    assert sorted(zip(src_idx.tolist(), tgt_idx.tolist(), strict=True)) == [
        (i, int(perm[i])) for i in range(m)
    ]
    assert np.all(np.diff(scores) <= 0)


@SETTINGS
@given(
    seed=st.integers(0, 2**32 - 1),
    m=st.integers(1, 30),
    n=st.integers(1, 30),
    k=st.integers(1, 1000),
    dual=st.booleans(),
)
def test_scores_match_definition_with_masks(seed, m, n, k, dual):
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(m, 16)).astype(np.float32)  # not unit: normalised inside
    tgt = rng.normal(size=(n, 16)).astype(np.float32)
    src_masks, tgt_masks = rng.random(m) > 0.3, rng.random(n) > 0.3
    src_idx, tgt_idx, scores = superpoint_correspondences(src, tgt, k, dual, src_masks, tgt_masks)

    valid_s, valid_t = np.flatnonzero(src_masks), np.flatnonzero(tgt_masks)
    expected_k = min(k, valid_s.size * valid_t.size)
    assert scores.shape == (expected_k,)
    if expected_k == 0:
        return
    # Naive definition over the valid sub-matrix.
    dist = np.square(
        unit(src[valid_s].astype(np.float64))[:, None] - unit(tgt[valid_t].astype(np.float64))[None]
    ).sum(-1)
    matrix = np.exp(-dist)
    if dual:
        matrix = matrix / matrix.sum(1, keepdims=True) * (matrix / matrix.sum(0, keepdims=True))
    full = np.zeros((m, n))
    full[np.ix_(valid_s, valid_t)] = matrix
    assert src_masks[src_idx].all() and tgt_masks[tgt_idx].all()
    assert len(set(zip(src_idx.tolist(), tgt_idx.tolist(), strict=True))) == expected_k
    np.testing.assert_allclose(scores, full[src_idx, tgt_idx], rtol=1e-4, atol=1e-7)
    # Nothing left out beats the smallest selected score.
    left_out = np.ones((m, n), bool)
    left_out[src_idx, tgt_idx] = False
    left_out &= src_masks[:, None] & tgt_masks[None, :]
    if left_out.any():
        assert full[left_out].max() <= scores.min() * (1 + 1e-4) + 1e-7


def test_dual_normalisation_prefers_distinctive_pairs():
    """Two near-identical sources both resemble target 0: that exact pair wins the raw
    correlation, but after dual normalisation the unambiguous pair (2, 1) wins."""
    src = unit(np.array([[1.0, 0.0, 0.0], [1.0, 0.1, 0.0], [0.0, 0.0, 1.0]]))
    tgt = unit(np.array([[1.0, 0.0, 0.0], [0.0, 0.45, 1.0]]))
    raw_src, raw_tgt, _ = superpoint_correspondences(src, tgt, 1, dual_normalization=False)
    dual_src, dual_tgt, _ = superpoint_correspondences(src, tgt, 1, dual_normalization=True)
    assert (raw_src[0], raw_tgt[0]) == (0, 0)
    assert (dual_src[0], dual_tgt[0]) == (2, 1)


def test_all_masked_returns_empty():
    src_idx, tgt_idx, scores = superpoint_correspondences(
        np.ones((3, 4)), np.ones((2, 4)), src_masks=np.zeros(3, bool)
    )
    assert src_idx.shape == tgt_idx.shape == scores.shape == (0,)
