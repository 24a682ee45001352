"""torch.onnx.export of the per-cloud encoder with dynamic point counts (TorchScript exporter).

Every point count is a dynamic axis: points_s / neighbors_s / upsampling_s dim 0 = num_points_s,
subsampling_s dim 0 = num_points_{s+1}, superpoint_bev_index dim 0 = num_points_4 (superpoints);
outputs superpoint_feats (num_points_4, d), fine_feats (num_points_1, df). Neighbour widths K_s,
the BEV image size and feature widths are static: they are fixed by the config stored in the
model's metadata, which the pipeline preprocesses with.

The TorchScript exporter (dynamo=False) is used because the dynamo exporter silently writes
opset 18 when asked for 17; the opset actually written is checked after export.
"""

from __future__ import annotations

import io
import warnings

import numpy as np
import onnx
import torch

from export.numerics import exact_atan2_symbolic, onnx_compatible_copy
from ugp_core.model import (
    ENCODER_INPUT_NAMES,
    ENCODER_OUTPUT_NAMES,
    UGP,
    CloudEncoder,
)
from ugp_core.preprocess import FINE_STAGE, CloudInputs, named_encoder_arrays

DEFAULT_OPSET = 17
NUM_STAGES = 5


def dynamic_axes() -> dict[str, dict[int, str]]:
    """Dynamic axis names of every encoder input and output (see module docstring)."""
    axes: dict[str, dict[int, str]] = {}
    for s in range(NUM_STAGES):
        axes[f"points_{s}"] = {0: f"num_points_{s}"}
        axes[f"neighbors_{s}"] = {0: f"num_points_{s}"}
    for s in range(NUM_STAGES - 1):
        axes[f"subsampling_{s}"] = {0: f"num_points_{s + 1}"}
        axes[f"upsampling_{s}"] = {0: f"num_points_{s}"}
    axes["superpoint_bev_index"] = {0: f"num_points_{NUM_STAGES - 1}"}
    axes["superpoint_feats"] = {0: f"num_points_{NUM_STAGES - 1}"}
    axes["fine_feats"] = {0: f"num_points_{FINE_STAGE}"}
    return axes


def check_example_sizes(named: dict[str, np.ndarray]) -> None:
    """Tracing with a size of 0 or 1, or with two dynamic axes (or a dynamic and a static axis) of
    equal size, lets the exporter specialise shapes; refuse such example inputs."""
    dynamic = {f"num_points_{s}": named[f"points_{s}"].shape[0] for s in range(NUM_STAGES)}
    static = {size for array in named.values() for size in array.shape[1:]}
    sizes = list(dynamic.values())
    problems = [name for name, n in dynamic.items() if n <= 1 or n in static or sizes.count(n) > 1]
    if problems:
        raise ValueError(
            f"example cloud unsuitable for tracing: point counts {dynamic} (problem axes "
            f"{problems}); need distinct counts > 1 that differ from the static sizes "
            f"{sorted(static)}"
        )


def written_opset(proto: onnx.ModelProto) -> int:
    """Version of the default ("" / ai.onnx) operator set the model imports."""
    versions = [entry.version for entry in proto.opset_import if entry.domain in ("", "ai.onnx")]
    if len(versions) != 1:
        raise ValueError(f"model imports {len(versions)} default-domain opsets")
    return int(versions[0])


def _check_dynamic_inputs(proto: onnx.ModelProto) -> None:
    axes = dynamic_axes()
    for value in list(proto.graph.input) + list(proto.graph.output):
        for axis, name in axes.get(value.name, {}).items():
            dim = value.type.tensor_type.shape.dim[axis]
            if dim.dim_param != name:
                raise RuntimeError(
                    f"{value.name} axis {axis} is not dynamic ({dim}); expected {name!r}"
                )


def _bypass_initializer_identities(proto: onnx.ModelProto) -> None:
    """Point the consumers of Identity(initializer) nodes at the initializer and drop the nodes.

    The exporter writes equal-valued parameters once, behind such Identity nodes (an untrained
    model's all-ones norm weights, for one); onnxruntime 1.32's basic optimisations then leave
    a Mul reading a removed value ("not a graph input, initializer, or output")."""
    initializers = {tensor.name for tensor in proto.graph.initializer}
    graph_outputs = {value.name for value in proto.graph.output}
    alias = {
        node.output[0]: node.input[0]
        for node in proto.graph.node
        if node.op_type == "Identity"
        and node.input[0] in initializers
        and node.output[0] not in graph_outputs
    }
    kept = [
        node
        for node in proto.graph.node
        if not (node.op_type == "Identity" and node.output[0] in alias)
    ]
    for node in kept:
        for i, name in enumerate(node.input):
            node.input[i] = alias.get(name, name)
    del proto.graph.node[:]
    proto.graph.node.extend(kept)


def _declare_feature_widths(proto: onnx.ModelProto, model: UGP) -> None:
    """Shape inference loses the superpoint width through F.normalize (a symbolic name comes
    out); the widths are fixed by the config, so declare them on the graph outputs."""
    widths = {
        "superpoint_feats": model.config.model.coarse_dim,
        "fine_feats": model.config.model.fine_dim,
    }
    for value in proto.graph.output:
        dim = value.type.tensor_type.shape.dim[1]
        dim.Clear()
        dim.dim_value = widths[value.name]


def export_encoder(model: UGP, example: CloudInputs, opset: int = DEFAULT_OPSET) -> onnx.ModelProto:
    """Trace the per-cloud encoder of `model` on `example` (a preprocessed real cloud) to ONNX.

    Raises ValueError for unsuitable example inputs and RuntimeError when the written graph does
    not have the requested opset or dynamic axes."""
    named = named_encoder_arrays(example)
    check_example_sizes(named)
    encoder = CloudEncoder(onnx_compatible_copy(model)).eval()
    args = tuple(torch.from_numpy(named[name]) for name in ENCODER_INPUT_NAMES)
    buffer = io.BytesIO()
    with torch.no_grad(), exact_atan2_symbolic(opset), warnings.catch_warnings():
        # Tracer warnings about Python constants (e.g. a torch.tensor(pi)) and about pruned,
        # unused inputs (upsampling_0) are expected; the graph is verified below instead.
        warnings.simplefilter("ignore")
        torch.onnx.export(
            encoder,
            args,
            buffer,
            input_names=list(ENCODER_INPUT_NAMES),
            output_names=list(ENCODER_OUTPUT_NAMES),
            opset_version=opset,
            dynamic_axes=dynamic_axes(),
            do_constant_folding=True,
            dynamo=False,
        )
    proto = onnx.load_from_string(buffer.getvalue())
    _bypass_initializer_identities(proto)
    _declare_feature_widths(proto, model)
    found = written_opset(proto)
    if found != opset:
        raise RuntimeError(f"asked for opset {opset}, the exporter wrote opset {found}")
    _check_dynamic_inputs(proto)
    return proto
