"""Sinkhorn with a dustbin: marginals, masks, and equality with a plain log-domain reference."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp

from ugp_core.matching import log_optimal_transport, sinkhorn

SETTINGS = settings(derandomize=True, max_examples=40, deadline=None)


def reference_log_optimal_transport(scores, dustbin, num_iterations, row_masks, col_masks):
    """Textbook float64 log-domain Sinkhorn (GeoTransformer LearnableLogOptimalTransport)."""
    batch, m, n = scores.shape
    padded = np.full((batch, m + 1, n + 1), float(dustbin))
    padded[:, :m, :n] = scores
    num_rows, num_cols = row_masks.sum(1).astype(float), col_masks.sum(1).astype(float)
    row_off = np.concatenate([~row_masks, (num_cols == 0)[:, None]], 1)
    col_off = np.concatenate([~col_masks, (num_rows == 0)[:, None]], 1)
    padded[row_off[:, :, None] | col_off[:, None, :]] = -np.inf
    norm = -np.log(num_rows + num_cols)
    with np.errstate(divide="ignore", invalid="ignore"):
        log_mu = np.concatenate([np.repeat(norm[:, None], m, 1), (np.log(num_cols) + norm)[:, None]], 1)
        log_nu = np.concatenate([np.repeat(norm[:, None], n, 1), (np.log(num_rows) + norm)[:, None]], 1)
        u, v = np.zeros((batch, m + 1)), np.zeros((batch, n + 1))
        for _ in range(num_iterations):
            u = np.where(row_off, 0.0, log_mu - logsumexp(padded + v[:, None, :], axis=2))
            v = np.where(col_off, 0.0, log_nu - logsumexp(padded + u[:, :, None], axis=1))
    return padded + u[:, :, None] + v[:, None, :] - norm[:, None, None]


@st.composite
def problems(draw, max_scale=2.0):
    seed = draw(st.integers(0, 2**32 - 1))
    batch, m, n = draw(st.integers(1, 6)), draw(st.integers(1, 40)), draw(st.integers(1, 40))
    masked = draw(st.booleans())
    rng = np.random.default_rng(seed)
    scale = rng.uniform(0.1, max_scale)
    scores = (rng.normal(size=(batch, m, n)) * scale).astype(np.float32)
    dustbin = float(rng.uniform(-1.0, 2.0))
    row_masks = rng.random((batch, m)) > 0.3 if masked else np.ones((batch, m), bool)
    col_masks = rng.random((batch, n)) > 0.3 if masked else np.ones((batch, n), bool)
    row_masks[:, 0] = True  # at least one valid row and column per item
    col_masks[:, 0] = True
    return scores, dustbin, row_masks, col_masks


@SETTINGS
@given(problem=problems())
def test_marginals_hold(problem):
    scores, dustbin, row_masks, col_masks = problem
    batch, m, n = scores.shape
    out = log_optimal_transport(scores, dustbin, 100, row_masks, col_masks)
    assert out.shape == (batch, m + 1, n + 1) and out.dtype == np.float32
    plan = np.exp(out.astype(np.float64))
    rows, cols = plan.sum(axis=2), plan.sum(axis=1)
    np.testing.assert_allclose(rows[:, :m][row_masks], 1.0, atol=1e-4)
    np.testing.assert_allclose(rows[:, m], col_masks.sum(1), atol=1e-4)
    np.testing.assert_allclose(cols[:, :n][col_masks], 1.0, atol=1e-4)
    np.testing.assert_allclose(cols[:, n], row_masks.sum(1), atol=1e-4)
    # Masked rows / columns are -inf (zero probability), never NaN.
    assert not np.isnan(out).any()
    assert np.all(out[:, :m][~row_masks] == -np.inf)
    assert np.all(np.swapaxes(out[:, :, :n], 1, 2)[~col_masks] == -np.inf)


@SETTINGS
@given(problem=problems(max_scale=150.0), num_iterations=st.integers(0, 60))
def test_equals_log_domain_reference(problem, num_iterations):
    """Same iterates as the textbook algorithm, also for score magnitudes far beyond float32's
    exp range (these exercise the absorption / exact-fallback paths)."""
    scores, dustbin, row_masks, col_masks = problem
    out = log_optimal_transport(scores, dustbin, num_iterations, row_masks, col_masks)
    expected = reference_log_optimal_transport(
        scores.astype(np.float64), dustbin, num_iterations, row_masks, col_masks
    )
    finite = np.isfinite(expected)
    np.testing.assert_array_equal(np.isfinite(out), finite)
    np.testing.assert_allclose(out[finite], expected[finite], atol=2e-3, rtol=1e-5)


def test_empty_sides_and_batch_independence():
    """No valid rows: every column goes to the dustbin row. Nothing valid: all -inf. Neither
    changes the other batch items."""
    rng = np.random.default_rng(0)
    scores = rng.normal(size=(3, 5, 7)).astype(np.float32)
    row_masks = np.ones((3, 5), bool)
    col_masks = np.ones((3, 7), bool)
    row_masks[1:] = False
    col_masks[2] = False
    out = log_optimal_transport(scores, 1.0, 50, row_masks, col_masks)
    alone = log_optimal_transport(scores[:1], 1.0, 50)
    np.testing.assert_allclose(out[0], alone[0], atol=1e-6)
    np.testing.assert_allclose(out[1, 5, :7], 0.0, atol=1e-6)  # exp = 1: column -> dustbin row
    assert np.all(out[1, :5] == -np.inf) and out[1, 5, 7] == -np.inf
    assert np.all(out[2] == -np.inf)


def test_dustbin_absorbs_unmatchable_rows():
    """A source point that scores poorly against every target point goes to the dustbin."""
    scores = np.full((1, 3, 3), -10.0, np.float32)
    scores[0, 0, 0] = scores[0, 1, 1] = 10.0
    plan = np.exp(log_optimal_transport(scores, 0.0, 200))
    assert plan[0, 0, 0] > 0.99 and plan[0, 1, 1] > 0.99
    assert plan[0, 2, 3] > 0.99  # row 2 -> dustbin column
    assert plan[0, 3, 2] > 0.99  # column 2 -> dustbin row


@settings(derandomize=True, max_examples=10, deadline=None)
@given(problem=problems(max_scale=20.0), force=st.sampled_from(["exact_fallback", "absorb_always"]))
def test_stabilisation_paths_equal_reference(problem, force):
    """Force every iteration through the exact log-domain fallback, or through an absorption;
    the iterates must not change. (Patched by hand: function-scoped fixtures and hypothesis
    do not mix.)"""
    scores, dustbin, row_masks, col_masks = problem
    name, value = ("DENOMINATOR_FLOOR", np.inf) if force == "exact_fallback" else ("SCALING_LIMIT", 1.0)
    saved = getattr(sinkhorn, name)
    setattr(sinkhorn, name, value)
    try:
        out = log_optimal_transport(scores, dustbin, 30, row_masks, col_masks)
    finally:
        setattr(sinkhorn, name, saved)
    expected = reference_log_optimal_transport(scores.astype(np.float64), dustbin, 30, row_masks, col_masks)
    finite = np.isfinite(expected)
    np.testing.assert_array_equal(np.isfinite(out), finite)
    np.testing.assert_allclose(out[finite], expected[finite], atol=2e-3, rtol=1e-5)
