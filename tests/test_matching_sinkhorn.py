"""Sinkhorn with a dustbin: marginals, masks, equality with a plain log-domain reference, and
early stopping at a marginal tolerance."""

import importlib.util
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp

from helpers.ci_guard import skip_outside_ci
from ugp_core.matching import (
    extract_point_correspondences,
    log_optimal_transport,
    sinkhorn,
)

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
        log_mu = np.concatenate(
            [np.repeat(norm[:, None], m, 1), (np.log(num_cols) + norm)[:, None]], 1
        )
        log_nu = np.concatenate(
            [np.repeat(norm[:, None], n, 1), (np.log(num_rows) + norm)[:, None]], 1
        )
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
    out = log_optimal_transport(scores, dustbin, 100, row_masks, col_masks, tolerance=None)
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
    out = log_optimal_transport(
        scores, dustbin, num_iterations, row_masks, col_masks, tolerance=None
    )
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
    name, value = (
        ("DENOMINATOR_FLOOR", np.inf) if force == "exact_fallback" else ("SCALING_LIMIT", 1.0)
    )
    saved = getattr(sinkhorn, name)
    setattr(sinkhorn, name, value)
    try:
        out = log_optimal_transport(scores, dustbin, 30, row_masks, col_masks, tolerance=None)
    finally:
        setattr(sinkhorn, name, saved)
    expected = reference_log_optimal_transport(
        scores.astype(np.float64), dustbin, 30, row_masks, col_masks
    )
    finite = np.isfinite(expected)
    np.testing.assert_array_equal(np.isfinite(out), finite)
    np.testing.assert_allclose(out[finite], expected[finite], atol=2e-3, rtol=1e-5)


# The last commit that changed ugp_core/matching/sinkhorn.py before early stopping existed.
FIXED_ITERATION_COMMIT = "c04a8782d67e535aa68af4ae990cbcc41611c093"


def marginal_error(out, row_masks, col_masks):
    """Max abs deviation of the row/column sums of exp(out) (B, m+1, n+1) from their targets."""
    plan = np.exp(out.astype(np.float64))
    row_target = np.concatenate([row_masks, col_masks.sum(1, keepdims=True)], 1)
    col_target = np.concatenate([col_masks, row_masks.sum(1, keepdims=True)], 1)
    return max(np.abs(plan.sum(2) - row_target).max(), np.abs(plan.sum(1) - col_target).max())


@pytest.fixture(scope="module")
def fixed_iteration_sinkhorn(tmp_path_factory):
    """ugp_core.matching.sinkhorn as it was before early stopping, read from git history."""
    shown = subprocess.run(
        ["git", "show", f"{FIXED_ITERATION_COMMIT}:ugp_core/matching/sinkhorn.py"],
        cwd=Path(__file__).resolve().parents[1],
        capture_output=True,
        text=True,
        check=False,
    )
    if shown.returncode != 0:
        skip_outside_ci(f"no git history with {FIXED_ITERATION_COMMIT[:7]}: {shown.stderr.strip()}")
    path = tmp_path_factory.mktemp("fixed_iteration") / "fixed_iteration_sinkhorn.py"
    path.write_text(shown.stdout)
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@settings(derandomize=True, max_examples=30, deadline=None)
@given(problem=problems(max_scale=150.0), num_iterations=st.integers(0, 60))
def test_no_tolerance_is_the_fixed_iteration_implementation(
    fixed_iteration_sinkhorn, problem, num_iterations
):
    """tolerance=None runs the previous implementation's iteration, also through the absorption /
    exact-fallback paths that large scores trigger. Its first iteration was log-domain; it is now
    a scaling iteration on the row-max-shifted kernel, so the plans agree to float32 rounding
    (exactly where the plan is 0 or the item has no iteration)."""
    scores, dustbin, row_masks, col_masks = problem
    args = (scores, dustbin, num_iterations, row_masks, col_masks)
    out = log_optimal_transport(*args, tolerance=None)
    previous = fixed_iteration_sinkhorn.log_optimal_transport(*args)
    np.testing.assert_array_equal(np.isfinite(out), np.isfinite(previous))
    np.testing.assert_allclose(np.exp(out), np.exp(previous), rtol=1e-4, atol=1e-6)
    if num_iterations == 0:
        np.testing.assert_array_equal(out, previous)


@SETTINGS
@given(problem=problems(), tolerance=st.sampled_from([1e-2, 1e-3, 3e-4]))
def test_tolerance_marginals_hold(problem, tolerance):
    """Every item stops within the tolerance (the cap is far away for these scores); float64
    re-summation of the float32 plan adds ~1e-6 per unit of target mass."""
    scores, dustbin, row_masks, col_masks = problem
    out = log_optimal_transport(scores, dustbin, 2000, row_masks, col_masks, tolerance=tolerance)
    assert not np.isnan(out).any()
    assert np.all(out[:, : scores.shape[1]][~row_masks] == -np.inf)
    assert marginal_error(out, row_masks, col_masks) <= tolerance + 1e-6 * (
        max(scores.shape[1:]) + 1
    )


@SETTINGS
@given(problem=problems(), tolerance=st.sampled_from([1e-2, 1e-3]))
def test_early_stop_is_the_first_iteration_within_tolerance(problem, tolerance):
    """One item: the early-stopped plan is bit for bit the fixed-iteration plan of some k below
    the cap, that plan is within the tolerance and the one of k - 1 iterations is not."""
    scores, dustbin, row_masks, col_masks = problem
    scores, row_masks, col_masks = scores[:1], row_masks[:1], col_masks[:1]
    cap = 300
    early = log_optimal_transport(scores, dustbin, cap, row_masks, col_masks, tolerance=tolerance)
    previous = None
    for k in range(1, cap):
        plan = log_optimal_transport(scores, dustbin, k, row_masks, col_masks, tolerance=None)
        if np.array_equal(plan, early):
            break
        previous = plan
    else:
        pytest.fail(f"the early-stopped plan is no fixed-iteration plan below the cap {cap}")
    slack = 1e-6 * (max(scores.shape[1:]) + 1)  # float64 re-summation of the float32 plan
    assert marginal_error(plan, row_masks, col_masks) <= tolerance + slack
    assert previous is None or marginal_error(previous, row_masks, col_masks) > tolerance - slack


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_early_stop_keeps_the_planted_correspondences(seed):
    """Planted matches in noisy patch pairs (pipeline shapes: 64 x 64, padding, sharp and weak
    pairs): the default tolerance yields exactly the mutual top-2 > 0.05 correspondences of 100
    full iterations, and those contain the planted matches."""
    rng = np.random.default_rng(seed)
    batch, size = 48, 64
    row_masks, col_masks = rng.random((batch, size)) > 0.1, rng.random((batch, size)) > 0.1
    sharpness = rng.uniform(0.5, 3.0, (batch, 1, 1))  # patch pairs from blurry to confident
    scores = rng.normal(size=(batch, size, size)) * sharpness
    planted = np.stack([rng.permutation(size) for _ in range(batch)])
    has_match = rng.random((batch, size)) < 0.6
    items, rows = np.nonzero(has_match)
    scores[items, rows, planted[items, rows]] += 4.0 * sharpness[items, 0, 0] + 2.0
    scores = scores.astype(np.float32)
    # Points that name their (patch, index): correspondences decode back to index pairs.
    index_points = np.stack(np.meshgrid(np.arange(batch), np.arange(size), indexing="ij"), -1)
    src_points = np.concatenate([index_points, np.zeros((batch, size, 1))], -1).astype(np.float32)
    tgt_points = np.concatenate([index_points, np.ones((batch, size, 1))], -1).astype(np.float32)

    def correspondences(**tolerance):
        out = log_optimal_transport(scores, 1.0, 100, row_masks, col_masks, **tolerance)
        return extract_point_correspondences(
            src_points,
            tgt_points,
            row_masks,
            col_masks,
            np.exp(out[:, :-1, :-1]),
            k=2,
            threshold=0.05,
        )

    full, early = correspondences(tolerance=None), correspondences()
    np.testing.assert_array_equal(early.patch_index, full.patch_index)
    np.testing.assert_array_equal(early.src_points, full.src_points)
    np.testing.assert_array_equal(early.tgt_points, full.tgt_points)
    np.testing.assert_allclose(early.scores, full.scores, atol=sinkhorn.DEFAULT_TOLERANCE)
    src_index, tgt_index = full.src_points[:, 1].astype(int), full.tgt_points[:, 1].astype(int)
    found = set(zip(full.patch_index.tolist(), src_index.tolist(), tgt_index.tolist(), strict=True))
    valid = has_match & row_masks & np.take_along_axis(col_masks, planted, 1)
    items, rows = np.nonzero(valid)
    recovered = [
        (b, i, planted[b, i]) in found for b, i in zip(items.tolist(), rows.tolist(), strict=True)
    ]
    assert np.mean(recovered) > 0.9


@pytest.mark.parametrize("tolerance", [0.0, -1e-3, float("nan")])
def test_tolerance_must_be_positive(tolerance):
    with pytest.raises(ValueError, match="tolerance"):
        log_optimal_transport(np.zeros((1, 2, 2), np.float32), 1.0, tolerance=tolerance)
