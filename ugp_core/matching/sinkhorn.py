"""Optimal transport with a dustbin (SuperGlue / GeoTransformer LearnableLogOptimalTransport).

The (m, n) score matrix of each patch pair is padded with a dustbin row and column holding one
scalar score. Marginals (SuperGlue): every valid real row and column carries mass 1, the dustbin
row carries n (valid columns), the dustbin column m (valid rows), all divided by m + n; masked
rows/columns carry no mass and come out as -inf. The result is the log transport plan times
(m + n), so exp(output) has row sums 1 (real rows) / n (dustbin row) and column sums 1 / m.

Numerics. The iteration is the log-domain Sinkhorn
    u = log_mu - logsumexp_j(S_ij + v_j),   v = log_nu - logsumexp_i(S_ij + u_i),
but a logsumexp over the whole batch per half-step costs ~10x a matrix-vector product. So
after one exact log-domain iteration the potentials are absorbed into a kernel
K = exp(S + u + v) (the current plan, well scaled), and the following iterations update scaling
vectors a, b in the exp domain (a = mu / K b, b = nu / K^T a) with batched matmuls. This is the
same iteration (u = u0 + log a, v = v0 + log b). Stability guards (absorption-stabilised
Sinkhorn, Schmitzer 2019): when a scaling leaves [1/SCALING_LIMIT, SCALING_LIMIT] it is absorbed
into the potentials and the kernel is rebuilt; when a denominator gets too small to be trusted,
that iteration is redone exactly in the log domain. Either way the result equals the log-domain
iteration to float32 rounding, for any score magnitude.
"""

from __future__ import annotations

import numpy as np

# Kernel entries below exp(-80) are set to 0: they cannot change a float32 sum whose terms are
# O(1 / (m + n)), and dropping them keeps the arithmetic out of slow subnormal floats.
LOG_KERNEL_FLOOR = -80.0
# Scalings beyond this factor are absorbed into the log potentials (kernel rebuilt).
SCALING_LIMIT = 1e4
# A Sinkhorn denominator below this is not trusted in float32; the iteration is redone exactly.
DENOMINATOR_FLOOR = 1e-20


def _logsumexp(x: np.ndarray, axis: int) -> np.ndarray:
    """Stable log(sum(exp(x))) along axis; -inf for an all -inf slice."""
    peak = np.max(x, axis=axis, keepdims=True)
    peak = np.where(np.isfinite(peak), peak, np.float32(0.0))
    with np.errstate(divide="ignore"):
        return np.log(np.exp(x - peak).sum(axis=axis)) + np.squeeze(peak, axis=axis)


def _log_domain_iteration(
    log_scores: np.ndarray,
    log_mu: np.ndarray,
    log_nu: np.ndarray,
    row_active: np.ndarray,
    col_active: np.ndarray,
    col_potential: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """One exact Sinkhorn iteration in the log domain; inactive potentials stay 0."""
    # Inactive rows/columns compute -inf - (-inf); np.where discards those NaNs.
    with np.errstate(invalid="ignore"):
        row_potential = np.where(
            row_active, log_mu - _logsumexp(log_scores + col_potential[:, None, :], axis=2), 0.0
        ).astype(np.float32)
        col_potential = np.where(
            col_active, log_nu - _logsumexp(log_scores + row_potential[:, :, None], axis=1), 0.0
        ).astype(np.float32)
    return row_potential, col_potential


def _kernel(log_scores: np.ndarray, row_potential: np.ndarray, col_potential: np.ndarray) -> np.ndarray:
    exponent = log_scores + row_potential[:, :, None] + col_potential[:, None, :]
    kernel = np.zeros_like(exponent)
    np.exp(exponent, out=kernel, where=exponent >= LOG_KERNEL_FLOOR)
    return kernel


def _trusted(denominator: np.ndarray) -> bool:
    """All denominators finite and >= DENOMINATOR_FLOOR (NaN fails both comparisons)."""
    return bool(denominator.min() >= DENOMINATOR_FLOOR and denominator.max() < np.inf)


def _sinkhorn_potentials(
    log_scores: np.ndarray,
    log_mu: np.ndarray,
    log_nu: np.ndarray,
    row_active: np.ndarray,
    col_active: np.ndarray,
    num_iterations: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Row (B, R) and column (B, C) log potentials after num_iterations Sinkhorn iterations."""
    batch, rows, cols = log_scores.shape
    row_potential = np.zeros((batch, rows), dtype=np.float32)
    col_potential = np.zeros((batch, cols), dtype=np.float32)
    if num_iterations <= 0:
        return row_potential, col_potential

    exact = (log_scores, log_mu, log_nu, row_active, col_active)
    row_potential, col_potential = _log_domain_iteration(*exact, col_potential)
    kernel = _kernel(log_scores, row_potential, col_potential)
    # Inactive rows/columns have all-zero kernel lines, so their denominators are exactly 0.
    # Adding 1 there (and using mass 1) pins their scaling to 1 without a masked division.
    row_inactive = (~row_active).astype(np.float32)
    col_inactive = (~col_active).astype(np.float32)
    mu = np.where(row_active, np.exp(log_mu), 1.0).astype(np.float32)
    nu = np.where(col_active, np.exp(log_nu), 1.0).astype(np.float32)
    row_scaling = np.ones((batch, rows), dtype=np.float32)
    col_scaling = np.ones((batch, cols), dtype=np.float32)

    # An untrusted (underflowed) denominator may divide by zero; that iteration is then redone.
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        for _ in range(num_iterations - 1):
            row_denominator = np.matmul(kernel, col_scaling[:, :, None])[:, :, 0] + row_inactive
            new_row_scaling = mu / row_denominator
            col_denominator = np.matmul(new_row_scaling[:, None, :], kernel)[:, 0, :] + col_inactive
            if not (_trusted(row_denominator) and _trusted(col_denominator)):
                row_potential, col_potential = _log_domain_iteration(
                    *exact, col_potential + np.log(col_scaling)
                )
                row_scaling[:] = 1.0
                col_scaling[:] = 1.0
                kernel = _kernel(log_scores, row_potential, col_potential)
                continue
            row_scaling = new_row_scaling
            col_scaling = nu / col_denominator
            largest = max(row_scaling.max(), col_scaling.max())
            smallest = min(row_scaling.min(), col_scaling.min())
            if largest > SCALING_LIMIT or smallest < 1.0 / SCALING_LIMIT:
                row_potential += np.log(row_scaling)
                col_potential += np.log(col_scaling)
                row_scaling[:] = 1.0
                col_scaling[:] = 1.0
                kernel = _kernel(log_scores, row_potential, col_potential)

    return row_potential + np.log(row_scaling), col_potential + np.log(col_scaling)


def log_optimal_transport(
    scores: np.ndarray,
    dustbin: float,
    num_iterations: int = 100,
    row_masks: np.ndarray | None = None,
    col_masks: np.ndarray | None = None,
) -> np.ndarray:
    """Log assignment matrix with a dustbin row and column, batched.

    scores: (B, m, n) float32 matching scores; dustbin: the scalar dustbin score; row_masks:
    (B, m) bool, col_masks: (B, n) bool, False = padding (None = all valid).
    Returns (B, m + 1, n + 1) float32 log plan scaled by (m_b + n_b) (valid counts of item b):
    exp(output) rows sum to 1 (valid real rows) and n_b (dustbin row), columns to 1 and m_b.
    Masked rows/columns are -inf. The final update is the column update, so column sums are exact
    and row sums converge with num_iterations.
    """
    scores = np.asarray(scores, dtype=np.float32)
    batch, m, n = scores.shape
    row_masks = np.ones((batch, m), bool) if row_masks is None else np.asarray(row_masks, dtype=bool)
    col_masks = np.ones((batch, n), bool) if col_masks is None else np.asarray(col_masks, dtype=bool)
    num_valid_rows = row_masks.sum(axis=1)
    num_valid_cols = col_masks.sum(axis=1)

    # A dustbin carries mass only when the other side has valid entries to absorb.
    row_active = np.concatenate([row_masks, (num_valid_cols > 0)[:, None]], axis=1)
    col_active = np.concatenate([col_masks, (num_valid_rows > 0)[:, None]], axis=1)

    log_scores = np.full((batch, m + 1, n + 1), np.float32(dustbin), dtype=np.float32)
    log_scores[:, :m, :n] = scores
    log_scores[~(row_active[:, :, None] & col_active[:, None, :])] = -np.inf

    norm = -np.log(np.maximum(num_valid_rows + num_valid_cols, 1)).astype(np.float32)
    with np.errstate(divide="ignore"):
        log_mu = np.concatenate(
            [np.zeros((batch, m), np.float32), np.log(num_valid_cols)[:, None].astype(np.float32)], axis=1
        ) + norm[:, None]
        log_nu = np.concatenate(
            [np.zeros((batch, n), np.float32), np.log(num_valid_rows)[:, None].astype(np.float32)], axis=1
        ) + norm[:, None]

    row_potential, col_potential = _sinkhorn_potentials(
        log_scores, log_mu, log_nu, row_active, col_active, num_iterations
    )
    log_plan = log_scores + (row_potential - norm[:, None])[:, :, None]
    log_plan += col_potential[:, None, :]
    return log_plan
