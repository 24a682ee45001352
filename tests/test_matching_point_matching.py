"""Point correspondence extraction: equals a naive per-patch loop; gathers the right points."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ugp_core.matching import Correspondences, extract_point_correspondences

SETTINGS = settings(derandomize=True, max_examples=60, deadline=None)


def naive_extraction(scores, src_masks, tgt_masks, k, threshold, mutual):
    """Loop over patches and entries: keep (i, j) if valid, > threshold, and in the top-k of
    row i and/or column j among valid entries."""
    selected = []
    for b in range(scores.shape[0]):
        valid = src_masks[b][:, None] & tgt_masks[b][None, :]
        masked = np.where(valid, scores[b], 0.0)
        for i in range(masked.shape[0]):
            for j in range(masked.shape[1]):
                if not valid[i, j] or masked[i, j] <= threshold:
                    continue
                in_row = np.sum(masked[i] > masked[i, j]) < k
                in_col = np.sum(masked[:, j] > masked[i, j]) < k
                if (in_row and in_col) if mutual else (in_row or in_col):
                    selected.append((b, i, j))
    return selected


@SETTINGS
@given(
    seed=st.integers(0, 2**32 - 1),
    batch=st.integers(1, 5),
    K=st.integers(1, 12),
    L=st.integers(1, 12),
    k=st.integers(1, 4),
    mutual=st.booleans(),
    threshold=st.sampled_from([0.0, 0.05, 0.2]),
)
def test_equals_naive_loop(seed, batch, K, L, k, mutual, threshold):
    rng = np.random.default_rng(seed)
    scores = rng.random((batch, K, L)).astype(np.float32) ** 3  # many small values
    src_masks, tgt_masks = rng.random((batch, K)) > 0.25, rng.random((batch, L)) > 0.25
    src_points = rng.normal(size=(batch, K, 3)).astype(np.float32)
    tgt_points = rng.normal(size=(batch, L, 3)).astype(np.float32)
    result = extract_point_correspondences(
        src_points,
        tgt_points,
        src_masks,
        tgt_masks,
        scores,
        k=k,
        threshold=threshold,
        mutual=mutual,
    )
    expected = naive_extraction(scores, src_masks, tgt_masks, k, threshold, mutual)
    assert isinstance(result, Correspondences) and len(result) == len(expected)
    if not expected:
        return
    b, i, j = map(np.array, zip(*expected, strict=True))
    np.testing.assert_array_equal(result.patch_index, b)
    np.testing.assert_array_equal(result.src_points, src_points[b, i])
    np.testing.assert_array_equal(result.tgt_points, tgt_points[b, j])
    np.testing.assert_array_equal(result.scores, scores[b, i, j])
    assert result.patch_index.dtype == np.int64 and result.src_points.dtype == np.float32


def test_padding_never_takes_a_topk_slot():
    """A padded column with a huge (garbage) score must not push a real match out of top-1."""
    scores = np.array([[[0.9, 5.0], [0.1, 0.2]]], np.float32)
    points = np.arange(6, dtype=np.float32).reshape(1, 2, 3)
    result = extract_point_correspondences(
        points, points, np.array([[True, True]]), np.array([[True, False]]), scores, k=1
    )
    np.testing.assert_array_equal(result.src_points, points[0, :1])
    np.testing.assert_array_equal(result.scores, np.float32([0.9]))


def test_tied_scores_share_a_rank():
    """Two equal best scores in a row are both within its top-1; a third, lower one is not."""
    scores = np.array([[[0.4, 0.4, 0.2]]], np.float32)
    points = np.arange(9, dtype=np.float32).reshape(1, 3, 3)
    result = extract_point_correspondences(
        points[:, :1], points, np.ones((1, 1), bool), np.ones((1, 3), bool), scores, k=1
    )
    np.testing.assert_array_equal(result.tgt_points, points[0, :2])
    np.testing.assert_array_equal(result.scores, np.float32([0.4, 0.4]))
