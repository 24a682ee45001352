r"""The encoder graph as onnxruntime optimises it for CPUs, saved so that no session redoes it.

The exported graph has ~6300 nodes, most of them shape arithmetic of the dynamic point axes.
onnxruntime's basic and extended passes (constant folding, shape-op elimination, MatMul / Gelu /
LayerNorm / attention fusions into com.microsoft kernels) halve it, but take about a second at
every session start: 1085 ms to create a session of the raw export against 162 ms for the
pre-optimised graph without further passes, on one 2-core host, with the same run time (1074 vs
916 ms on the sample scan) and outputs within 5e-7 of each other (relative to their scale).

The saved graph also carries the shapes of its intermediate tensors (ONNX shape inference, run
after the passes, which drop them): served without passes, onnxruntime then plans its buffers
knowing them. Encode of the sample pair, bundled model with and without them, both served
without passes, alternated in one run, 2 threads, on a shared 2-core host: 0.99-1.17x wall and
0.99-1.19x CPU over four runs, median paired ratio 1.12x wall / 1.04x CPU in the one run in ABBA
order; outputs bit-identical. A small gain, likely from buffer reuse (CPU sessions run without a
memory arena): in a 1-thread profile the Clip of the KPConv influences took 64 instead of 329 ms
of kernel time.

Only levels up to "extended" are saved: they are the same on every x86-64 CPU. The "all" level
adds layout transforms chosen for the CPU at hand, which a saved file must not carry. Exports
made before this step still load (a session then optimises them at every start, as before).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import onnx
import onnxruntime as ort

from export.metadata import set_metadata
from ugp_core.pipeline.model_metadata import KEY_GRAPH_OPTIMIZATION

SAVED_LEVEL = "extended"


def optimize_graph(proto: onnx.ModelProto) -> onnx.ModelProto:
    """proto as onnxruntime's CPU provider rewrites it at the "extended" level, with the shapes of
    its intermediate tensors inferred, proto's metadata, producer and doc string, and
    KEY_GRAPH_OPTIMIZATION recording the level and the onnxruntime version that applied it."""
    with tempfile.TemporaryDirectory() as scratch:
        raw, optimized = Path(scratch) / "raw.onnx", Path(scratch) / "optimized.onnx"
        onnx.save(proto, raw)
        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED
        options.optimized_model_filepath = str(optimized)
        ort.InferenceSession(str(raw), options, providers=["CPUExecutionProvider"])
        result = onnx.shape_inference.infer_shapes(onnx.load(str(optimized)))
    result.producer_name, result.doc_string = proto.producer_name, proto.doc_string
    del result.metadata_props[:]
    result.metadata_props.extend(proto.metadata_props)
    set_metadata(
        result, {KEY_GRAPH_OPTIMIZATION: {"level": SAVED_LEVEL, "onnxruntime": ort.__version__}}
    )
    return result
