"""export/numerics.py: the ONNX-compatible replacements compute what torch computes, and fix the
two measured torch -> onnxruntime gaps (atan2 signs, float32 norm statistics)."""

from __future__ import annotations

import copy
import io
import itertools
import warnings

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from export.numerics import ProductStatisticsGroupNorm, exact_atan2_symbolic, onnx_compatible_copy
from ugp_core.model.blocks import PointGroupNorm

pytestmark = pytest.mark.torch


def _run_onnx(
    module: nn.Module, inputs: dict[str, torch.Tensor], opset: int = 17
) -> list[np.ndarray]:
    buffer = io.BytesIO()
    names = list(inputs)
    with exact_atan2_symbolic(opset), warnings.catch_warnings():
        warnings.simplefilter(
            "ignore", DeprecationWarning
        )  # "legacy TorchScript exporter": chosen on purpose
        torch.onnx.export(
            module,
            tuple(inputs.values()),
            buffer,
            input_names=names,
            opset_version=opset,
            dynamo=False,
            dynamic_axes={name: {0: f"n_{name}"} for name in names},
        )
    session = ort.InferenceSession(buffer.getvalue(), providers=["CPUExecutionProvider"])
    return session.run(None, {name: t.numpy() for name, t in inputs.items()})


class _Atan2(nn.Module):
    def forward(self, y: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return torch.atan2(y, x)


def test_exact_atan2_matches_torch_on_signed_zeros_and_axes():
    values = [0.0, -0.0, 1.0, -1.0, 1e-30, -1e-30, 3.5, -2.0, 1e30, -1e30]
    y, x = (
        torch.tensor(v, dtype=torch.float32)
        for v in zip(*itertools.product(values, values), strict=True)
    )
    (onnx_angles,) = _run_onnx(_Atan2(), {"y": y, "x": x})
    torch_angles = torch.atan2(y, x).numpy()
    assert np.isfinite(onnx_angles).all()
    np.testing.assert_allclose(onnx_angles, torch_angles, rtol=0, atol=1e-6)
    # The trap the default decomposition falls into: atan2(+0, x < 0) must be +pi, not -pi.
    positive_zero_left = (y.numpy() == 0) & ~np.signbit(y.numpy()) & (x.numpy() < 0)
    assert positive_zero_left.any() and np.allclose(onnx_angles[positive_zero_left], np.pi)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_exact_atan2_matches_torch_on_random_inputs(seed):
    rng = np.random.default_rng(seed)
    # Half the entries exactly zero (both signs), where atan2 decompositions go wrong.
    y = torch.from_numpy(
        (rng.normal(0, 10, 64) * rng.choice([0.0, -0.0, 1.0], 64)).astype(np.float32)
    )
    x = torch.from_numpy(
        (rng.normal(0, 10, 64) * rng.choice([0.0, -0.0, 1.0], 64)).astype(np.float32)
    )
    (onnx_angles,) = _run_onnx(_Atan2(), {"y": y, "x": x})
    np.testing.assert_allclose(onnx_angles, torch.atan2(y, x).numpy(), rtol=0, atol=1e-6)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([(8, 2), (8, 8), (16, 4)]), st.integers(3, 300))
def test_product_statistics_group_norm_equals_torch_group_norm(seed, channels_groups, length):
    channels, groups = channels_groups
    torch.manual_seed(seed)
    reference = nn.GroupNorm(groups, channels)
    nn.init.normal_(reference.weight)
    nn.init.normal_(reference.bias)
    x = torch.randn(1, channels, length) * 5 + 3
    replaced = ProductStatisticsGroupNorm.replacing(reference)
    torch.testing.assert_close(replaced(x), reference(x), rtol=0, atol=2e-5)


def test_product_statistics_instance_norm_equals_torch_instance_norm():
    torch.manual_seed(0)
    reference = nn.InstanceNorm2d(6, affine=True)
    nn.init.normal_(reference.weight)
    nn.init.normal_(reference.bias)
    x = torch.randn(1, 6, 17, 23)
    torch.testing.assert_close(
        ProductStatisticsGroupNorm.replacing(reference)(x), reference(x), rtol=0, atol=2e-5
    )


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([(8, 2), (8, 8), (16, 4)]), st.integers(3, 300))
def test_product_statistics_point_group_norm_equals_point_group_norm(seed, channels_groups, length):
    channels, groups = channels_groups
    torch.manual_seed(seed)
    reference = PointGroupNorm(groups, channels)
    nn.init.normal_(reference.norm.weight)
    nn.init.normal_(reference.norm.bias)
    x = torch.randn(length, channels) * 5 + 3
    replaced = ProductStatisticsGroupNorm.replacing(reference)
    assert replaced.channels_last
    torch.testing.assert_close(replaced(x), reference(x), rtol=0, atol=2e-5)


def test_onnx_compatible_copy_replaces_norms_and_keeps_the_original():
    torch.manual_seed(0)
    model = nn.Sequential(
        nn.Conv2d(1, 4, 3), nn.InstanceNorm2d(4, affine=True), nn.Sequential(nn.GroupNorm(2, 4))
    )
    clone = onnx_compatible_copy(model)
    assert not any(isinstance(m, (nn.GroupNorm, nn.InstanceNorm2d)) for m in clone.modules())
    assert sum(isinstance(m, ProductStatisticsGroupNorm) for m in clone.modules()) == 2
    assert isinstance(model[1], nn.InstanceNorm2d) and isinstance(model[2][0], nn.GroupNorm)
    x = torch.randn(1, 1, 20, 30)
    torch.testing.assert_close(clone(x), model(x), rtol=0, atol=2e-5)


def test_onnx_compatible_copy_normalises_point_features_without_transposes():
    model = nn.Sequential(nn.Linear(3, 8), PointGroupNorm(4, 8))
    clone = onnx_compatible_copy(model)
    assert not any(isinstance(m, (PointGroupNorm, nn.GroupNorm)) for m in clone.modules())
    assert clone[1].channels_last
    x = torch.randn(50, 3)
    torch.testing.assert_close(clone(x), model(x), rtol=0, atol=2e-5)
    buffer = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            clone,
            (x,),
            buffer,
            input_names=["x"],
            opset_version=17,
            dynamo=False,
            dynamic_axes={"x": {0: "n"}},
        )
    assert "Transpose" not in {
        node.op_type for node in onnx.load_from_string(buffer.getvalue()).graph.node
    }


def test_product_statistics_norm_is_accurate_in_onnxruntime_on_a_sparse_bev_image():
    """The case that motivated it: ~3 % occupied 512 x 512 image through conv + instance norm."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    image = torch.from_numpy((rng.random((1, 1, 512, 512)) < 0.03).astype(np.float32))
    stem = nn.Sequential(
        nn.Conv2d(1, 8, 3, padding=1, bias=False), nn.InstanceNorm2d(8, affine=True)
    ).eval()
    with torch.no_grad():
        exact = stem.double()(image.double()).numpy()
    stem = stem.float()
    (onnx_out,) = _run_onnx(onnx_compatible_copy(stem), {"image": image})
    assert np.abs(onnx_out - exact).max() < 2e-5


def test_product_statistics_point_norm_is_accurate_in_onnxruntime_on_a_large_cloud():
    """Stage-0 sized point features (20k points, two channels a group, means well away from
    zero): onnxruntime's float32 products stay near a float64 reference of the same float32
    inputs (a one-pass E[x^2] - mean^2 variance is ~3e-4 off here)."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    channels = 64
    feats = rng.normal(size=(20_000, channels)) * rng.uniform(0.1, 3.0, channels) + rng.normal(
        0, 5, channels
    )
    feats = feats.astype(np.float32)
    norm = PointGroupNorm(32, channels).eval()
    nn.init.normal_(norm.norm.weight)
    nn.init.normal_(norm.norm.bias)
    with torch.no_grad():
        exact = copy.deepcopy(norm).double()(torch.from_numpy(feats.astype(np.float64))).numpy()
    exported = onnx_compatible_copy(norm)
    assert isinstance(exported, ProductStatisticsGroupNorm) and exported.channels_last
    (onnx_out,) = _run_onnx(exported, {"feats": torch.from_numpy(feats)})
    assert np.abs(onnx_out - exact).max() < 2e-5
