"""Optimal transport with a dustbin (SuperGlue / GeoTransformer LearnableLogOptimalTransport).

The (m, n) score matrix of each patch pair is padded with a dustbin row and column holding one
scalar score. Marginals (SuperGlue): every valid real row and column carries mass 1, the dustbin
row carries n (valid columns), the dustbin column m (valid rows), all divided by m + n; masked
rows/columns carry no mass and come out as -inf. The result is the log transport plan times
(m + n), so exp(output) has row sums 1 (real rows) / n (dustbin row) and column sums 1 / m.

Numerics. The iteration is the log-domain Sinkhorn
    u = log_mu - logsumexp_j(S_ij + v_j),   v = log_nu - logsumexp_i(S_ij + u_i),
but a logsumexp over the whole batch per half-step costs ~10x a matrix-vector product. So the
potentials start at u0 = -(row max of S), v0 = 0, absorbed into a kernel K = exp(S + u0 + v0)
(entries <= 1, a 1 in every active row, and the dustbin row's 1s in every active column), and
every iteration updates scaling vectors a, b in the exp domain (a = mu / K b, b = nu / K^T a)
with batched matmuls. This is the same iteration (u = u0 + log a, v = v0 + log b), the first
one included. Stability guards (absorption-stabilised
Sinkhorn, Schmitzer 2019): when a scaling leaves [1/SCALING_LIMIT, SCALING_LIMIT] it is absorbed
into the potentials and the kernel is rebuilt; when a denominator gets too small to be trusted,
that iteration is redone exactly in the log domain. Either way the result equals the log-domain
iteration to float32 rounding, for any score magnitude.

Early stopping. The last half-step of every iteration is the column update, so the column sums
of the current plan are exact (to rounding) and its marginal error is the row error. That comes
for free in the scaling domain: the next iteration's row denominator K b is the current plan's
row sum divided by a, so |a * K b - mu| costs one elementwise pass over (B, R) against the two
(B, R, C) products of an iteration. Each patch pair is its own transport problem and they
converge at very different rates (on pipeline scores: median 3-14 iterations to 1e-3, up to
6 % not within 100), so the stop is per item: converged items leave the batch and keep the
plan of the iteration at which they were last checked within the tolerance; the rest iterate
on, up to the cap. An item alone in its batch gets, bit for bit, the plan of the first
iteration within the tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Kernel entries below exp(-80) are set to 0: they cannot change a float32 sum whose terms are
# O(1 / (m + n)), and dropping them keeps the arithmetic out of slow subnormal floats.
LOG_KERNEL_FLOOR = -80.0
# Scalings beyond this factor are absorbed into the log potentials (kernel rebuilt).
SCALING_LIMIT = 1e4
# A Sinkhorn denominator below this is not trusted in float32; the iteration is redone exactly.
DENOMINATOR_FLOOR = 1e-20
# Default early-stopping tolerance on the marginals of exp(output) (max abs deviation; real rows
# and columns carry 1). Measured on the 256 x 64 x 64 patch scores of 3 simulated hdl64 val pairs
# (random-init and 241-iteration compact models, also scores x4; ~22k correspondences): at 1e-3
# the mutual top-2 > 0.05 correspondences equal those of 100 full iterations (probabilities within
# 5e-4); 3e-3 changed 3 of them, 1e-2 11. 1e-4 costs ~15 % more scaling iterations.
DEFAULT_TOLERANCE = 1e-3
# Converged items are dropped from the batch once they are this share of the items still iterating.
COMPACTION_SHARE = 0.25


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


def _kernel(
    log_scores: np.ndarray, row_potential: np.ndarray, col_potential: np.ndarray
) -> np.ndarray:
    kernel = log_scores + row_potential[:, :, None]
    kernel += col_potential[:, None, :]
    below = ~(kernel >= LOG_KERNEL_FLOOR)  # NaN included, as exp's where= would leave 0 there
    np.exp(kernel, out=kernel)
    kernel[below] = 0.0
    return kernel


def _trusted(denominator: np.ndarray) -> bool:
    """All denominators finite and >= DENOMINATOR_FLOOR (NaN fails both comparisons)."""
    return bool(denominator.min() >= DENOMINATOR_FLOOR and denominator.max() < np.inf)


@dataclass
class _LiveItems:
    """Scaling-domain state of the batch items still iterating; `items` (L,) are their indices
    in the batch, every other array is (L, ...) in the same order but `batch_inputs`."""

    items: np.ndarray
    # log_scores, log_mu, log_nu, row_active, col_active of the WHOLE batch (B, ...): the
    # arguments of _log_domain_iteration, rarely needed, so taken at `items` only then rather
    # than copied at every compaction.
    batch_inputs: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    kernel: np.ndarray
    row_potential: np.ndarray
    col_potential: np.ndarray
    row_scaling: np.ndarray
    col_scaling: np.ndarray
    mu: np.ndarray
    nu: np.ndarray
    row_inactive: np.ndarray
    col_inactive: np.ndarray
    row_tolerance: np.ndarray | None

    def select(self, keep: np.ndarray) -> _LiveItems:
        """The items where keep (L,) bool is True (copies)."""
        # take() on the small arrays and compress() on the (L, R, C) kernel: 2-5x faster than a
        # boolean index at these sizes (79 x 61 x 60: 50 against 82 us), the same rows.
        rows = np.flatnonzero(keep)
        tolerance = self.row_tolerance
        return _LiveItems(
            items=self.items.take(rows),
            batch_inputs=self.batch_inputs,
            kernel=np.compress(keep, self.kernel, axis=0),
            row_potential=self.row_potential.take(rows, axis=0),
            col_potential=self.col_potential.take(rows, axis=0),
            row_scaling=self.row_scaling.take(rows, axis=0),
            col_scaling=self.col_scaling.take(rows, axis=0),
            mu=self.mu.take(rows, axis=0),
            nu=self.nu.take(rows, axis=0),
            row_inactive=self.row_inactive.take(rows, axis=0),
            col_inactive=self.col_inactive.take(rows, axis=0),
            row_tolerance=None if tolerance is None else tolerance.take(rows, axis=0),
        )

    def exact_inputs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The live items' log_scores, log_mu, log_nu, row_active, col_active."""
        scores, log_mu, log_nu, row_active, col_active = self.batch_inputs
        at = self.items
        return scores[at], log_mu[at], log_nu[at], row_active[at], col_active[at]

    def store(self, which: np.ndarray | slice, row_out: np.ndarray, col_out: np.ndarray) -> None:
        """Write the log potentials of the chosen live items into the (B, R) / (B, C) outputs."""
        row_out[self.items[which]] = (self.row_potential + np.log(self.row_scaling))[which]
        col_out[self.items[which]] = (self.col_potential + np.log(self.col_scaling))[which]


def _sinkhorn_potentials(
    log_scores: np.ndarray,
    log_mu: np.ndarray,
    log_nu: np.ndarray,
    row_active: np.ndarray,
    col_active: np.ndarray,
    num_iterations: int,
    row_tolerance: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Row (B, R) and column (B, C) log potentials after num_iterations Sinkhorn iterations; with
    row_tolerance ((B, 1), in the units of mu) an item stops once its row sums are within it of
    mu (None = all iterations)."""
    batch, rows, cols = log_scores.shape
    row_out = np.zeros((batch, rows), dtype=np.float32)
    col_out = np.zeros((batch, cols), dtype=np.float32)
    if num_iterations <= 0:
        return row_out, col_out

    # Start from the scores shifted by their row maxima: every kernel entry is <= 1 and every
    # active row holds a 1, so the first scaling iteration is the exact log-domain one without
    # its two logsumexp passes (a dustbin row of 1s keeps each active column sum away from 0).
    row_potential = -np.max(log_scores, axis=2)
    row_potential[~np.isfinite(row_potential)] = 0.0
    col_potential = col_out.copy()
    # Inactive rows/columns have all-zero kernel lines, so their denominators are exactly 0.
    # Adding 1 there (and using mass 1) pins their scaling to 1 without a masked division.
    live = _LiveItems(
        items=np.arange(batch),
        batch_inputs=(log_scores, log_mu, log_nu, row_active, col_active),
        kernel=_kernel(log_scores, row_potential, col_potential),
        row_potential=row_potential,
        col_potential=col_potential,
        row_scaling=np.ones((batch, rows), dtype=np.float32),
        col_scaling=np.ones((batch, cols), dtype=np.float32),
        mu=np.where(row_active, np.exp(log_mu), 1.0).astype(np.float32),
        nu=np.where(col_active, np.exp(log_nu), 1.0).astype(np.float32),
        row_inactive=(~row_active).astype(np.float32),
        col_inactive=(~col_active).astype(np.float32),
        row_tolerance=row_tolerance,
    )

    # An untrusted (underflowed) denominator may divide by zero; that iteration is then redone.
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        for _ in range(num_iterations):
            row_denominator = np.matmul(live.kernel, live.col_scaling[:, :, None])[:, :, 0]
            row_denominator += live.row_inactive
            rows_trusted = _trusted(row_denominator)
            if live.row_tolerance is not None and rows_trusted:
                # Inactive rows: scaling 1, denominator 1, mass 1 -> error exactly 0.
                row_error = np.abs(live.row_scaling * row_denominator - live.mu)
                converged = np.all(row_error <= live.row_tolerance, axis=1)
                num_converged = int(np.count_nonzero(converged))
                if num_converged == len(live.items):
                    break
                # Dropping items copies the live arrays (~ two iterations of work), so finished
                # items ride along until they are a sizeable share of the live ones.
                if num_converged >= COMPACTION_SHARE * len(live.items):
                    live.store(converged, row_out, col_out)
                    live = live.select(~converged)
                    row_denominator = row_denominator[~converged]
            new_row_scaling = live.mu / row_denominator
            col_denominator = np.matmul(new_row_scaling[:, None, :], live.kernel)[:, 0, :]
            col_denominator += live.col_inactive
            if not (rows_trusted and _trusted(col_denominator)):
                exact = live.exact_inputs()
                live.row_potential, live.col_potential = _log_domain_iteration(
                    *exact, live.col_potential + np.log(live.col_scaling)
                )
                live.row_scaling[:] = 1.0
                live.col_scaling[:] = 1.0
                live.kernel = _kernel(exact[0], live.row_potential, live.col_potential)
                continue
            live.row_scaling = new_row_scaling
            live.col_scaling = live.nu / col_denominator
            largest = max(live.row_scaling.max(), live.col_scaling.max())
            smallest = min(live.row_scaling.min(), live.col_scaling.min())
            if largest > SCALING_LIMIT or smallest < 1.0 / SCALING_LIMIT:
                live.row_potential += np.log(live.row_scaling)
                live.col_potential += np.log(live.col_scaling)
                live.row_scaling[:] = 1.0
                live.col_scaling[:] = 1.0
                live.kernel = _kernel(
                    live.batch_inputs[0][live.items], live.row_potential, live.col_potential
                )

    live.store(slice(None), row_out, col_out)
    return row_out, col_out


def log_optimal_transport(
    scores: np.ndarray,
    dustbin: float,
    num_iterations: int = 100,
    row_masks: np.ndarray | None = None,
    col_masks: np.ndarray | None = None,
    *,
    tolerance: float | None = DEFAULT_TOLERANCE,
) -> np.ndarray:
    """Log assignment matrix with a dustbin row and column, batched.

    scores: (B, m, n) float32 matching scores; dustbin: the scalar dustbin score; row_masks:
    (B, m) bool, col_masks: (B, n) bool, False = padding (None = all valid).
    Returns (B, m + 1, n + 1) float32 log plan scaled by (m_b + n_b) (valid counts of item b):
    exp(output) rows sum to 1 (valid real rows) and n_b (dustbin row), columns to 1 and m_b.
    Masked rows/columns are -inf. The final update is the column update, so column sums are exact
    and row sums converge with num_iterations.
    tolerance: each item b stops before num_iterations (the cap) once every row and column sum
    of exp(output[b]) is within this absolute distance of its target (checked every iteration);
    items that do not get there run to the cap. None runs all num_iterations exactly as without
    early stopping. Float32 rounding limits the reachable tolerance to ~1e-5 (smaller ones just
    run to the cap).
    """
    if tolerance is not None and not tolerance > 0:
        raise ValueError(f"tolerance must be > 0 or None, got {tolerance}")
    scores = np.asarray(scores, dtype=np.float32)
    batch, m, n = scores.shape
    row_masks = (
        np.ones((batch, m), bool) if row_masks is None else np.asarray(row_masks, dtype=bool)
    )
    col_masks = (
        np.ones((batch, n), bool) if col_masks is None else np.asarray(col_masks, dtype=bool)
    )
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
        log_mu = (
            np.concatenate(
                [
                    np.zeros((batch, m), np.float32),
                    np.log(num_valid_cols)[:, None].astype(np.float32),
                ],
                axis=1,
            )
            + norm[:, None]
        )
        log_nu = (
            np.concatenate(
                [
                    np.zeros((batch, n), np.float32),
                    np.log(num_valid_rows)[:, None].astype(np.float32),
                ],
                axis=1,
            )
            + norm[:, None]
        )

    # The output is the plan times mass = m_b + n_b, so its tolerance is tolerance / mass in mu
    # units.
    row_tolerance = None if tolerance is None else (np.float32(tolerance) * np.exp(norm))[:, None]
    row_potential, col_potential = _sinkhorn_potentials(
        log_scores, log_mu, log_nu, row_active, col_active, num_iterations, row_tolerance
    )
    log_plan = log_scores + (row_potential - norm[:, None])[:, :, None]
    log_plan += col_potential[:, None, :]
    return log_plan
