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
   stays at ~2e-6 of a float64 reference. `TwoPassGroupNorm` computes the same function with the
   mean and variance reduced in float64 (then normalises in float32): ~1e-6 in onnxruntime.

`onnx_compatible_copy(model)` applies (2) to a deep copy; `exact_atan2_symbolic()` applies (1)
while exporting. Neither changes what the torch model computes (checked by tests/test_export_numerics.py).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator
from contextlib import contextmanager

import torch
from torch import nn

ATAN2_SYMBOL = "aten::atan2"


class TwoPassGroupNorm(nn.Module):
    """Same function as nn.GroupNorm / affine nn.InstanceNorm (num_groups = channels) on
    (B, C, *) float32 tensors; statistics reduced in float64, two passes (mean, then variance)."""

    def __init__(self, num_groups: int, eps: float, weight: nn.Parameter | None, bias: nn.Parameter | None):
        super().__init__()
        self.num_groups, self.eps = num_groups, eps
        self.weight, self.bias = weight, bias

    @classmethod
    def replacing(cls, module: nn.Module) -> TwoPassGroupNorm:
        if isinstance(module, nn.GroupNorm):
            return cls(module.num_groups, module.eps, module.weight, module.bias)
        if isinstance(module, nn.InstanceNorm2d) and not module.track_running_stats:
            return cls(module.num_features, module.eps, module.weight, module.bias)
        raise TypeError(f"no two-pass replacement for {module!r}")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        groups = x.reshape(x.shape[0], self.num_groups, -1)
        wide = groups.double()
        mean = wide.mean(dim=-1, keepdim=True)
        variance = (wide - mean).pow(2).mean(dim=-1, keepdim=True)
        y = ((groups - mean.float()) / torch.sqrt(variance.float() + self.eps)).reshape(x.shape)
        if self.weight is None:
            return y
        channel_shape = (1, -1) + (1,) * (x.dim() - 2)
        return y * self.weight.reshape(channel_shape) + self.bias.reshape(channel_shape)


def onnx_compatible_copy(model: nn.Module) -> nn.Module:
    """Deep copy of `model` (eval mode) with every GroupNorm / InstanceNorm2d replaced by
    TwoPassGroupNorm. The original is untouched."""
    clone = copy.deepcopy(model).eval()
    for parent in list(clone.modules()):
        for name, child in list(parent.named_children()):
            if isinstance(child, (nn.GroupNorm, nn.InstanceNorm2d)):
                setattr(parent, name, TwoPassGroupNorm.replacing(child))
    return clone


def _negative_or_minus_zero(g, value):
    """Sign bit of value: x < 0, or x == 0 with 1 / x == -inf (x = -0.0)."""
    zero = g.op("CastLike", g.op("Constant", value_t=torch.tensor(0.0)), value)
    one = g.op("CastLike", g.op("Constant", value_t=torch.tensor(1.0)), value)
    minus_zero = g.op("And", g.op("Equal", value, zero), g.op("Less", g.op("Div", one, value), zero))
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
    safe_x = g.op("Where", y_is_zero, g.op("CastLike", g.op("Constant", value_t=torch.tensor(1.0)), x), x)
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
