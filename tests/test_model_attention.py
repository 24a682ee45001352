"""Progressive masks, the RPE attention and the geometric embedding against literal formulas."""

import math

import numpy as np
import pytest
import torch

from ugp_core.model.attention import RPESelfAttention, progressive_masks
from ugp_core.model.geometric_embedding import (
    ANGLE_BINS,
    DISTANCE_BIN,
    GeometricStructureEmbedding,
    SinusoidalEmbedding,
    triplet_angles,
)

pytestmark = pytest.mark.torch


@pytest.mark.parametrize("seed,num_layers", [(0, 2), (1, 3), (2, 6)])
def test_progressive_masks_equal_formula(seed, num_layers):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-30, 30, (25, 3)).astype(np.float32)
    masks = progressive_masks(torch.from_numpy(points), num_layers).numpy()
    d = np.linalg.norm(points[:, None].astype(np.float64) - points[None], axis=-1)
    for k in range(1, num_layers + 1):
        for i in range(len(points)):
            want = d[i] <= k * d[i].max() / num_layers + 1e-4  # float32 tolerance at the boundary
            strict = d[i] <= k * d[i].max() / num_layers - 1e-4
            got = masks[k - 1, i]
            assert np.all(got <= want) and np.all(got >= strict)
    assert masks[-1].all()  # last layer is global
    assert masks[0].sum() < masks[-1].sum()  # first layer really is local
    assert np.all(np.diagonal(masks, axis1=1, axis2=2))  # a superpoint always sees itself


def test_rpe_attention_equals_literal_scores():
    torch.manual_seed(0)
    dim, heads, m = 16, 4, 9
    layer = RPESelfAttention(dim, heads)
    x = torch.randn(m, dim)
    embedding = torch.randn(m, m, dim)
    mask = torch.rand(m, m) > 0.3
    mask |= torch.eye(m, dtype=torch.bool)
    got = layer(x, embedding, mask)
    # Literal: e_ij = q_i (k_j + r_ij W_R)^T / sqrt(d_head), masked softmax, weighted values.
    hd = dim // heads
    q = layer.proj_q(x).view(m, heads, hd)
    k = layer.proj_k(x).view(m, heads, hd)
    v = layer.proj_v(x).view(m, heads, hd)
    r = layer.proj_r(embedding).view(m, m, heads, hd)
    scores = torch.einsum("ihc,jhc->hij", q, k) + torch.einsum("ihc,ijhc->hij", q, r)
    scores = (scores / math.sqrt(hd)).masked_fill(~mask, float("-inf"))
    attended = torch.einsum("hij,jhc->ihc", torch.softmax(scores, -1), v).reshape(m, dim)
    want = layer.feed_forward(layer.norm(x + layer.out(attended)))
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)


def literal_embedding(module, points, quantise):
    """GeoTransformer's formula evaluated directly (optionally on the rounded d and angles)."""
    d = torch.cdist(points.double(), points.double()).float()
    angles = triplet_angles(points, d, module.angle_k)
    if quantise:
        d = torch.round(d / DISTANCE_BIN) * DISTANCE_BIN
        step = math.pi / (ANGLE_BINS - 1)
        angles = torch.round(angles / step) * step
    sin_d = SinusoidalEmbedding(module.distance_projection.proj.in_features)
    dp, ap = module.distance_projection.proj, module.angle_projection.proj
    sigma_d = DISTANCE_BIN / module.distance_projection.grid[1]
    sigma_a = (math.pi / (ANGLE_BINS - 1)) / module.angle_projection.grid[1]
    return dp(sin_d(d / sigma_d)) + ap(sin_d(angles / sigma_a)).max(dim=2).values


def test_geometric_embedding_equals_formula():
    torch.manual_seed(0)
    module = GeometricStructureEmbedding(32, sigma_d=4.8, sigma_a_deg=15.0, angle_k=3)
    points = torch.rand(30, 3) * 60
    with torch.no_grad():
        got = module(points)
        assert torch.isfinite(got).all()
        torch.testing.assert_close(
            got, literal_embedding(module, points, True), rtol=1e-4, atol=1e-4
        )
        # Rounding to DISTANCE_BIN / ANGLE_BINS changes the embedding by well under 1 %.
        exact = literal_embedding(module, points, False)
        assert (got - exact).abs().max() < 0.01 * exact.abs().max()


def test_triplet_angles_are_finite_and_zero_on_the_diagonal():
    points = torch.tensor([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0]])
    d = torch.cdist(points, points)
    angles = triplet_angles(points, d, 3)
    assert torch.isfinite(angles).all()
    assert torch.all(angles[torch.arange(5), torch.arange(5)] == 0)
    # p0's neighbours are p1, p2, p3 (distance 1): angle to p4 = (1,1,0) is 45 deg from p1 and p2.
    np.testing.assert_allclose(
        sorted(angles[0, 4].tolist()), [math.pi / 4, math.pi / 4, math.pi / 2], atol=1e-6
    )


def test_max_of_rows_gradient_equals_autograd_of_maximum():
    from ugp_core.model.geometric_embedding import _MaxOfRows

    torch.manual_seed(0)
    table = torch.randn(50, 6, requires_grad=True)
    bins = torch.randint(0, 50, (3, 7, 5))
    weights = torch.randn(7, 5, 6)
    (_MaxOfRows.apply(table, bins) * weights).sum().backward()
    fused = table.grad.clone()
    table.grad = None
    reference = torch.maximum(torch.maximum(table[bins[0]], table[bins[1]]), table[bins[2]])
    (reference * weights).sum().backward()
    torch.testing.assert_close(fused, table.grad)
    with torch.no_grad():
        torch.testing.assert_close(_MaxOfRows.apply(table, bins), reference)
