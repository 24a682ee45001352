"""Ground truth, losses and the training Sinkhorn against literal / numpy references; tiny
overfit."""

import numpy as np
import pytest
import torch

from helpers.model_scenes import pair_inputs, tiny_config
from ugp_core.config import LossConfig
from ugp_core.geometry import apply_transform
from ugp_core.matching import log_optimal_transport
from ugp_core.model import UGP, UGPLoss, make_pair_batch
from ugp_core.model.fine_matching import LearnableLogOptimalTransport
from ugp_core.model.losses import OverlapCircleLoss
from ugp_core.model.supervision import build_pair_supervision

pytestmark = pytest.mark.torch


def brute_force_overlaps(src, tgt, transform, radius):
    """GeoTransformer's patch overlap for every superpoint pair, by dense point distances."""
    sp, tp = src.partition, tgt.partition
    src_fine = apply_transform(src.fine_points.astype(np.float64), transform)
    tgt_fine = tgt.fine_points.astype(np.float64)
    result = {}
    for i in range(len(sp.node_masks)):
        a = src_fine[sp.knn_indices[i][sp.knn_masks[i]]]
        for j in range(len(tp.node_masks)):
            b = tgt_fine[tp.knn_indices[j][tp.knn_masks[j]]]
            if len(a) == 0 or len(b) == 0:
                continue
            close = np.linalg.norm(a[:, None] - b[None], axis=-1) < radius
            overlap = (close.any(1).mean() + close.any(0).mean()) / 2
            if overlap > 0:
                result[(i, j)] = overlap
    return result


def test_superpoint_overlaps_equal_brute_force():
    config = tiny_config()
    src, tgt, transform, sup = pair_inputs(config, 3, num_points=900, radius=10.0)
    want = brute_force_overlaps(src, tgt, transform, config.loss.matching_radius)
    got = {
        tuple(map(int, ij)): float(o)
        for ij, o in zip(sup.node_corr_indices, sup.node_corr_overlaps, strict=True)
    }
    assert len(want) > 10 and got.keys() == want.keys()
    np.testing.assert_allclose([got[k] for k in want], list(want.values()), rtol=1e-6)
    # Sampled point-matching targets are positives, and their point matches are the GT pairs.
    assert all(
        want[tuple(map(int, ij))] > config.loss.positive_overlap for ij in sup.fine_node_corr
    )
    b = 0
    i, j = sup.fine_node_corr[b]
    a = apply_transform(
        src.fine_points[src.partition.knn_indices[i][src.partition.knn_masks[i]]].astype(
            np.float64
        ),
        transform,
    )
    c = tgt.fine_points[tgt.partition.knn_indices[j][tgt.partition.knn_masks[j]]]
    close = np.linalg.norm(a[:, None] - c[None], axis=-1) < config.loss.matching_radius
    got_map = sup.fine_point_matches[b][: len(a), : len(c)]
    np.testing.assert_array_equal(got_map, close)
    assert sup.fine_point_matches[b].sum() == close.sum()  # nothing on padding


def naive_circle_loss(dists, overlaps, c: LossConfig):
    """GeoTransformer WeightedCircleLoss, row by row (float64)."""
    pos, neg = overlaps > c.positive_overlap, overlaps == 0

    def lines(d, o, p, n):
        out = []
        for r in range(d.shape[0]):
            if not (p[r].any() and n[r].any()):
                continue
            wp = np.where(p[r], np.maximum(d[r] - c.positive_optimal, 0) * np.sqrt(o[r]), 0.0)
            wn = np.where(n[r], np.maximum(c.negative_optimal - d[r], 0), 0.0)
            lp = np.log(np.exp(c.log_scale * (d[r] - c.positive_margin) * wp).sum())
            ln = np.log(np.exp(c.log_scale * (c.negative_margin - d[r]) * wn).sum())
            out.append(np.log1p(np.exp(lp + ln)) / c.log_scale)
        return np.mean(out)

    return (lines(dists, overlaps, pos, neg) + lines(dists.T, overlaps.T, pos.T, neg.T)) / 2


def test_circle_loss_equals_naive_formula():
    rng = np.random.default_rng(0)
    c = LossConfig()
    src = torch.nn.functional.normalize(torch.randn(12, 8, dtype=torch.float64), dim=1)
    tgt = torch.nn.functional.normalize(torch.randn(10, 8, dtype=torch.float64), dim=1)
    pairs = np.array([(i, j) for i in range(12) for j in range(10) if rng.random() < 0.25])
    overlaps = rng.uniform(0.02, 0.9, len(pairs))
    got = OverlapCircleLoss(c)(src, tgt, torch.from_numpy(pairs), torch.from_numpy(overlaps)).item()
    dense = np.zeros((12, 10))
    dense[pairs[:, 0], pairs[:, 1]] = overlaps
    dists = np.sqrt(np.maximum(2 - 2 * src.numpy() @ tgt.numpy().T, 0) + 1e-12)
    assert got == pytest.approx(naive_circle_loss(dists, dense, c), rel=1e-6)


@pytest.mark.parametrize("seed", [0, 1])
def test_torch_sinkhorn_equals_numpy(seed):
    rng = np.random.default_rng(seed)
    scores = rng.normal(0, 2, (5, 7, 6)).astype(np.float32)
    row_masks = rng.random((5, 7)) > 0.2
    col_masks = rng.random((5, 6)) > 0.2
    row_masks[:, 0] = col_masks[:, 0] = True
    ot = LearnableLogOptimalTransport(num_iterations=100, dustbin_init=0.7)
    with torch.no_grad():
        got = ot(
            torch.from_numpy(scores), torch.from_numpy(row_masks), torch.from_numpy(col_masks)
        ).numpy()
    want = log_optimal_transport(scores, 0.7, 100, row_masks, col_masks, tolerance=None)
    valid = (
        np.concatenate([row_masks, np.ones((5, 1), bool)], 1)[:, :, None]
        & np.concatenate([col_masks, np.ones((5, 1), bool)], 1)[:, None, :]
    )
    np.testing.assert_allclose(got[valid], want[valid], atol=2e-4)
    assert np.all(got[~valid] < -1e9)  # masked entries carry no mass


def test_a_pair_with_no_shared_patch_runs_and_supervises_nothing():
    # Thinned far fields 40 m apart can leave no ground-truth patch pair: the step must still run
    # (it crashed the product run at iteration 939), and move no weight.
    config = tiny_config()
    torch.manual_seed(0)
    model = UGP(config)
    src, tgt, transform, _ = pair_inputs(config, 0)
    # Claim the target lies 1 km away: no source patch overlaps a target patch.
    far = transform.copy()
    far[:3, 3] += [1000.0, 0.0, 0.0]
    supervision = build_pair_supervision(src, tgt, far, config.loss, np.random.default_rng(0))
    assert len(supervision.fine_node_corr) == 0
    batch = make_pair_batch(src, tgt, far, supervision)
    output = model(batch)
    assert output.fine_log_assignment.shape[0] == 0
    losses = UGPLoss(config.loss)(output, batch)
    assert float(losses["loss"]) == 0.0 and float(losses["fine_loss"]) == 0.0
    losses["loss"].backward()
    assert all(p.grad is None or not p.grad.any() for p in model.parameters())


def test_losses_decrease_on_a_tiny_overfit():
    config = tiny_config()
    torch.manual_seed(0)
    model = UGP(config)
    criterion = UGPLoss(config.loss)
    batch = make_pair_batch(*pair_inputs(config, 0))
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    history = []
    for _ in range(30):
        losses = criterion(model(batch), batch)
        optimizer.zero_grad()
        losses["loss"].backward()
        optimizer.step()
        history.append({k: float(v.detach()) for k, v in losses.items()})
    assert history[-1]["coarse_loss"] < 0.7 * history[0]["coarse_loss"]
    assert history[-1]["fine_loss"] < 0.8 * history[0]["fine_loss"]


@pytest.mark.parametrize("score_scale", [3.0, 30.0])
def test_scaling_domain_sinkhorn_equals_log_domain_with_gradients(score_scale):
    torch.manual_seed(1)
    ot = LearnableLogOptimalTransport(num_iterations=50, dustbin_init=0.5)
    scores = (torch.randn(6, 9, 8) * score_scale).requires_grad_()
    row_masks, col_masks = torch.rand(6, 9) > 0.3, torch.rand(6, 8) > 0.3
    row_masks[:, 0] = col_masks[:, 0] = True
    weights = torch.randn(6, 10, 9)
    scaling_runs = []
    original = ot._scaling_sinkhorn
    ot._scaling_sinkhorn = lambda *args: scaling_runs.append(1) or original(*args)
    results = []
    for scaling in (True, False):
        scores.grad = ot.dustbin.grad = None
        if not scaling:  # force the log-domain loop
            ot._scaling_sinkhorn = lambda *args: None
        out = ot(scores, row_masks, col_masks)
        valid = out > -1e9
        (out.masked_fill(~valid, 0) * weights).sum().backward()
        results.append((out.detach(), valid, scores.grad.clone(), ot.dustbin.grad.clone()))
    assert scaling_runs == [1]
    (a, va, ga, da), (b, vb, gb, db) = results
    assert torch.equal(va, vb) and torch.isfinite(ga).all() and torch.isfinite(da)
    torch.testing.assert_close(a[va], b[vb], atol=1e-3, rtol=1e-4)
    torch.testing.assert_close(ga, gb, atol=1e-3, rtol=1e-3)
    torch.testing.assert_close(da, db, atol=1e-2, rtol=1e-3)
