"""Export-time replacements that make the ONNX graph compute what the torch model computes.

Two gaps between torch and the TorchScript ONNX exporter + onnxruntime, measured on this model:

1. atan2. The exporter decomposes atan2(y, x) as atan(y / x) +- pi with the sign chosen by
   `y > 0`, so atan2(+0, x < 0) gives -pi where torch gives +pi, and atan2(0, 0) gives NaN where
   torch gives 0. Triplet angles in the geometric embedding hit the first case on real scans
   (collinear superpoints), turning a 180 deg angle into -180 deg. `exact_atan2` is a decomposition
   that matches torch.atan2 for all finite inputs, +-pi chosen by the sign bit of y (so -0.0 too),
   up to float rounding of atan and the sign of a zero result.
2. Instance / group normalisation. opset 17 has no GroupNormalization, so both export as
   InstanceNormalization, and onnxruntime's CPU kernels (InstanceNormalization, and ReduceMean
   too) accumulate float32 sums sequentially. Over the 262k pixels of the sparse 512 x 512 BEV
   image that costs ~2e-3 absolute error right after the stem, where torch (pairwise summation)
   stays at ~2e-6 of a float64 reference. `ProductStatisticsGroupNorm` computes the same function
   with the mean and variance (two passes) taken as matrix products with an averaging vector:
   onnxruntime's blocked GEMM accumulation keeps them within ~1e-6 of float64 in float32, without
   the float64 casts that cost a fifth of the encoder's time in an earlier version. It also
   normalises the point features (N, C) where they lie, so the exported PointGroupNorm needs no
   transposes.

`onnx_compatible_copy(model)` applies (2) to a deep copy; `exact_atan2_symbolic()` applies (1)
while exporting. Neither changes what the torch model computes (checked by
tests/test_export_numerics.py).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator
from contextlib import contextmanager

import torch
from torch import nn

from ugp_core.model.blocks import PointGroupNorm

ATAN2_SYMBOL = "aten::atan2"


class ProductStatisticsGroupNorm(nn.Module):
    """Same function as nn.GroupNorm / affine nn.InstanceNorm2d on (B, C, *) float32 tensors, or
    as PointGroupNorm on (N, C) point features (channels_last): statistics as float32 products
    with an averaging vector, variance of the centred values (two passes)."""

    def __init__(
        self,
        num_groups: int,
        eps: float,
        weight: nn.Parameter | None,
        bias: nn.Parameter | None,
        channels_last: bool = False,
    ):
        super().__init__()
        self.num_groups, self.eps, self.channels_last = num_groups, eps, channels_last
        self.weight, self.bias = weight, bias

    @classmethod
    def replacing(cls, module: nn.Module) -> ProductStatisticsGroupNorm:
        if isinstance(module, PointGroupNorm):
            norm = module.norm
            return cls(norm.num_groups, norm.eps, norm.weight, norm.bias, channels_last=True)
        if isinstance(module, nn.GroupNorm):
            return cls(module.num_groups, module.eps, module.weight, module.bias)
        if isinstance(module, nn.InstanceNorm2d) and not module.track_running_stats:
            return cls(module.num_features, module.eps, module.weight, module.bias)
        raise TypeError(f"no product-statistics replacement for {module!r}")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self._points(x) if self.channels_last else self._channels_first(x)

    def _channels_first(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, C, *, W) -> same shape. Means over rows of W as products with a (W, 1) averaging
        vector, then over the group's rows: a static image size would otherwise fold a whole
        image's worth of averaging weights into the graph."""
        batch, channels, width = x.shape[0], x.shape[1], x.shape[-1]
        groups = x.reshape(batch, self.num_groups, -1, width)  # (B, G, R, W)
        averaging = torch.ones_like(groups[0, 0, :1, :]).T / width  # (W, 1)

        def group_means(values: torch.Tensor) -> torch.Tensor:  # (B, G, R, W) -> (B, G, 1, 1)
            return (values @ averaging).mean(dim=2, keepdim=True)

        centred = groups - group_means(groups)
        inverse_std = torch.rsqrt(group_means(centred * centred) + self.eps)
        y = (centred * inverse_std).reshape(batch, channels, -1)
        if self.weight is not None:
            y = y * self.weight.reshape(1, -1, 1) + self.bias.reshape(1, -1, 1)
        return y.reshape(x.shape)

    def _points(self, x: torch.Tensor) -> torch.Tensor:
        """x (N, C): each group's statistics over all N points and its C / G channels. A (1, N)
        product sums N values in one accumulation, so the mean is corrected by the mean of the
        centred values, whose smaller magnitude carries a smaller rounding error (the corrected
        two-pass algorithm; measured on random 13k x 64 features: 1.1e-5 -> 5e-6 off float64 on
        one draw, no change on the 20k-point draw of tests/test_export_numerics.py)."""
        channels = x.shape[1]
        averaging = torch.ones_like(x[:, 0]).unsqueeze(0) / x.shape[0]  # (1, N)

        def group_means(values: torch.Tensor) -> torch.Tensor:  # (N, C) -> (1, C)
            means = (averaging @ values).reshape(self.num_groups, -1).mean(dim=1, keepdim=True)
            return means.expand(-1, channels // self.num_groups).reshape(1, channels)

        centred = x - group_means(x)
        correction = group_means(centred)
        variance = group_means(centred * centred) - correction * correction
        scale = torch.rsqrt(variance + self.eps)
        if self.weight is not None:
            scale = scale * self.weight
            return centred * scale + (self.bias - correction * scale)
        return (centred - correction) * scale


def onnx_compatible_copy(model: nn.Module) -> nn.Module:
    """Deep copy of `model` (eval mode) with every PointGroupNorm, GroupNorm and InstanceNorm2d
    replaced by ProductStatisticsGroupNorm. The original is untouched."""
    norms = (PointGroupNorm, nn.GroupNorm, nn.InstanceNorm2d)
    clone = copy.deepcopy(model).eval()
    if isinstance(clone, norms):  # the model is itself a norm: no parent to replace it in
        return ProductStatisticsGroupNorm.replacing(clone)
    for parent in list(clone.modules()):
        for name, child in list(parent.named_children()):
            if isinstance(child, norms):
                setattr(parent, name, ProductStatisticsGroupNorm.replacing(child))
    return clone


def _negative_or_minus_zero(g, value):
    """Sign bit of value: x < 0, or x == 0 with 1 / x == -inf (x = -0.0)."""
    zero = g.op("CastLike", g.op("Constant", value_t=torch.tensor(0.0)), value)
    one = g.op("CastLike", g.op("Constant", value_t=torch.tensor(1.0)), value)
    minus_zero = g.op(
        "And", g.op("Equal", value, zero), g.op("Less", g.op("Div", one, value), zero)
    )
    return g.op("Or", g.op("Less", value, zero), minus_zero)


def exact_atan2(g, y, x):
    """ONNX atan2(y, x) for finite inputs:
    x > 0 or x = +0:  atan(y / x)            (0 for y = +-0)
    x < 0 or x = -0:  atan(y / x) +- pi      (+-pi for y = +-0; the sign bit of y decides)"""
    pi = g.op("CastLike", g.op("Constant", value_t=torch.tensor(math.pi)), y)
    zero = g.op("CastLike", g.op("Constant", value_t=torch.tensor(0.0)), y)
    y_negative, x_negative = _negative_or_minus_zero(g, y), _negative_or_minus_zero(g, x)
    signed_pi = g.op("Where", y_negative, g.op("Neg", pi), pi)
    y_is_zero = g.op("Equal", y, zero)
    # y / x is NaN for 0 / 0; divide by 1 there instead and fix the value below.
    safe_x = g.op(
        "Where", y_is_zero, g.op("CastLike", g.op("Constant", value_t=torch.tensor(1.0)), x), x
    )
    principal = g.op("Atan", g.op("Div", y, safe_x))
    general = g.op("Where", x_negative, g.op("Add", principal, signed_pi), principal)
    on_x_axis = g.op("Where", x_negative, signed_pi, y)
    return g.op("Where", y_is_zero, on_x_axis, general)


@contextmanager
def exact_atan2_symbolic(opset: int) -> Iterator[None]:
    """Use exact_atan2 for aten::atan2 while exporting at `opset` (TorchScript exporter)."""
    torch.onnx.register_custom_op_symbolic(ATAN2_SYMBOL, exact_atan2, opset)
    try:
        yield
    finally:
        torch.onnx.unregister_custom_op_symbolic(ATAN2_SYMBOL, opset)
