"""KPConv against a naive per-point loop, and the fixed kernel disposition."""

import numpy as np
import pytest
import torch

from ugp_core.geometry import radius_neighbors
from ugp_core.model.kpconv import KERNEL_SHELL_RATIO, KernelGeometry, KPConv, kernel_points

pytestmark = pytest.mark.torch


def naive_kpconv(s_feats, q_points, s_points, neighbors, kernel, sigma, weights):
    """Literal KPConv: loop over queries, real neighbours and kernel points (float64)."""
    num_supports = len(s_points)
    out = np.zeros((len(q_points), weights.shape[2]))
    for m, q in enumerate(q_points):
        real = [h for h in neighbors[m] if h < num_supports]
        for h in real:
            for k, p in enumerate(kernel):
                w = max(0.0, 1.0 - np.linalg.norm(s_points[h] - q - p) / sigma)
                out[m] += w * s_feats[h] @ weights[k]
        out[m] /= max(len(real), 1)
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kpconv_equals_naive_loop(seed):
    rng = np.random.default_rng(seed)
    s_points = rng.uniform(-1, 1, (40, 3)).astype(np.float32)
    q_points = s_points[rng.choice(40, 12, replace=False)] + rng.normal(0, 0.05, (12, 3)).astype(
        np.float32
    )
    radius, sigma, k, c_in, c_out = 0.8, 0.4, 15, 3, 5
    neighbors = radius_neighbors(q_points, s_points, radius, 10)
    neighbors[0] = len(s_points)  # a query with only shadow neighbours -> zero output
    geometry = KernelGeometry(k, radius, sigma)
    conv = KPConv(c_in, c_out, k)
    torch.manual_seed(seed)
    torch.nn.init.normal_(conv.weights)  # unit-scale weights: outputs far from zero
    s_feats = rng.normal(size=(40, c_in)).astype(np.float32)
    with torch.no_grad():
        influence = geometry(
            torch.from_numpy(q_points), torch.from_numpy(s_points), torch.from_numpy(neighbors)
        )
        got = conv(torch.from_numpy(s_feats), torch.from_numpy(neighbors), influence).numpy()
    weights = conv.weights.detach().numpy().reshape(k, c_in, c_out).astype(np.float64)
    want = naive_kpconv(
        s_feats.astype(np.float64),
        q_points.astype(np.float64),
        s_points.astype(np.float64),
        neighbors,
        kernel_points(k, radius).astype(np.float64),
        sigma,
        weights,
    )
    assert np.abs(want).max() > 0.1  # the comparison is not between zeros
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-5)
    assert np.all(got[0] == 0)


def test_kernel_disposition_is_fixed_centre_plus_shell():
    radius = 1.275
    kernel = kernel_points(15, radius)
    assert kernel.shape == (15, 3)
    np.testing.assert_array_equal(kernel[0], 0)
    np.testing.assert_allclose(
        np.linalg.norm(kernel[1:], axis=1), KERNEL_SHELL_RATIO * radius, rtol=1e-6
    )
    # Near-uniform shell: no two outer points closer than half the mean nearest-neighbour gap.
    d = np.linalg.norm(kernel[1:, None] - kernel[None, 1:], axis=-1) + np.eye(14) * 1e9
    assert d.min(1).min() > 0.5 * d.min(1).mean()
    np.testing.assert_array_equal(kernel, kernel_points(15, radius))  # deterministic


@pytest.mark.parametrize("in_dim", [1, 3])
def test_occupancy_is_the_convolution_of_all_one_features(in_dim):
    rng = np.random.default_rng(in_dim)
    s_points = rng.uniform(-1, 1, (40, 3)).astype(np.float32)
    q_points = s_points[:15]
    neighbors = radius_neighbors(q_points, s_points, 0.8, 10)
    neighbors[0] = len(s_points)  # only the shadow: output 0 either way
    geometry, conv = KernelGeometry(15, 0.8, 0.4), KPConv(in_dim, 6, 15)
    torch.nn.init.normal_(conv.weights)
    with torch.no_grad():
        influence = geometry(
            torch.from_numpy(q_points), torch.from_numpy(s_points), torch.from_numpy(neighbors)
        )
        ones = torch.ones(len(s_points), in_dim)
        want = conv(ones, torch.from_numpy(neighbors), influence)
        got = conv.occupancy(influence)
    assert want.abs().max() > 0.1
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)
