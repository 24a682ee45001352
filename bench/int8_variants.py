"""int8 variants of an encoder export for bench_encoder (measured there, not shipped).

Two onnxruntime quantisations of the weight MatMul / Gemm nodes (the ones whose second input is
an initializer; the KPConv and attention MatMuls between two activations stay fp32):
  - "dynamic": int8 weights, activations quantised per run (no calibration);
  - "qdq": static QDQ, uint8 activations with ranges calibrated (MinMax) on simulated scans of
    every sensor in SENSORS, from worlds whose seeds no dataset split uses.
Both leave fp32 the groups whose int8 outputs lose the features: quantising every weight node
with dynamic int8 gave superpoint cosine 0.08 against fp32 on the sample source scan; per group
(`bench_encoder --sensitivity`), /encoder/kernels 0.19, /encoder/kernels_1 0.79 (the KPConv
kernel-point MatMuls on point offsets, whose metre-scale values int8 cannot resolve) and
/bev_encoder/stages 0.985, every other group >= 0.9996.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import onnx
from onnxruntime.quantization import (
    CalibrationDataReader,
    CalibrationMethod,
    QuantFormat,
    QuantType,
    quantize_dynamic,
    quantize_static,
)

SENSORS = ("hdl64", "hdl32", "vlp16", "vlp32c", "os1-64", "os1-128", "pandar64")
STYLES = ("urban", "suburban", "rural", "highway", "boulevard")
# Dataset worlds use seeds 100000-300002 (train/val/test, see data/sim/*/dataset.json) and the
# sample pair 50000001; calibration worlds must be none of them.
CALIBRATION_SEED = 700000
FP32_GROUPS = ("/encoder/kernels", "/bev_encoder/stages")
QUANTISED_OPS = ("MatMul", "Gemm")
# The quantiser's shape inference does not type the outputs of com.microsoft ops of a saved
# optimised graph; they are all float32.
_EXTRA = {"DefaultTensorType": onnx.TensorProto.FLOAT}


def weight_nodes(model: onnx.ModelProto) -> list[str]:
    """Names of the MatMul / Gemm nodes whose second input is an initializer (a weight)."""
    weights = {initializer.name for initializer in model.graph.initializer}
    return [
        node.name
        for node in model.graph.node
        if node.op_type in QUANTISED_OPS and node.input[1] in weights
    ]


def node_groups(names: list[str]) -> dict[str, list[str]]:
    """Node names grouped by module path (first two levels, repeat indices dropped):
    "/encoder/stages.2.1/unary1/MatMul" -> "/encoder/stages"."""
    groups: dict[str, list[str]] = {}
    for name in names:
        groups.setdefault(re.sub(r"\.\d+", "", "/".join(name.split("/")[:3])), []).append(name)
    return groups


def mixed_nodes(model: onnx.ModelProto) -> list[str]:
    """The weight nodes outside FP32_GROUPS: the nodes both variants quantise."""
    return [name for name in weight_nodes(model) if not name.startswith(FP32_GROUPS)]


def calibration_clouds(scans_per_sensor: int) -> list[np.ndarray]:
    """(N, 3) float32 scans, scans_per_sensor of each sensor in SENSORS, every second frame of
    one drive a sensor (worlds of CALIBRATION_SEED + sensor index)."""
    from ugp_core.data.sequence import SimulatedDrive, SimulationSpec

    clouds = []
    for index, sensor in enumerate(SENSORS):
        spec = SimulationSpec(
            style=STYLES[index % len(STYLES)],
            sensor=sensor,
            num_frames=2 * scans_per_sensor,
            seed=CALIBRATION_SEED + index,
        )
        drive = SimulatedDrive(spec)
        clouds += [
            np.asarray(drive.scan(2 * k).points, np.float32) for k in range(scans_per_sensor)
        ]
    return clouds


class _Feeds(CalibrationDataReader):
    def __init__(self, feeds: list[dict[str, np.ndarray]]):
        self._feeds: Iterator[dict[str, np.ndarray]] = iter(feeds)

    def get_next(self) -> dict[str, np.ndarray] | None:
        return next(self._feeds, None)


def _strip_quantiser_metadata(path: Path) -> None:
    """Drop the quantiser's "onnx.infer" property: UGP metadata values are JSON, it is not."""
    model = onnx.load(str(path))
    kept = [prop for prop in model.metadata_props if prop.key != "onnx.infer"]
    del model.metadata_props[:]
    model.metadata_props.extend(kept)
    onnx.save(model, str(path))


def quantize_dynamic_variant(source: Path, out: Path, nodes: list[str]) -> Path:
    """source with `nodes` dynamically quantised (int8 weights) -> out."""
    quantize_dynamic(
        str(source),
        str(out),
        op_types_to_quantize=list(QUANTISED_OPS),
        nodes_to_quantize=nodes,
        weight_type=QuantType.QInt8,
        extra_options=_EXTRA,
    )
    _strip_quantiser_metadata(out)
    return out


def quantize_qdq_variant(
    source: Path, out: Path, nodes: list[str], feeds: list[dict[str, np.ndarray]]
) -> Path:
    """source with `nodes` statically quantised (QDQ: uint8 activations calibrated on the encoder
    input feeds `feeds`, int8 per-channel weights, biases left fp32) -> out."""
    quantize_static(
        str(source),
        str(out),
        _Feeds(feeds),
        quant_format=QuantFormat.QDQ,
        op_types_to_quantize=list(QUANTISED_OPS),
        nodes_to_quantize=nodes,
        activation_type=QuantType.QUInt8,
        weight_type=QuantType.QInt8,
        per_channel=True,
        calibrate_method=CalibrationMethod.MinMax,
        extra_options={**_EXTRA, "QuantizeBias": False},
    )
    _strip_quantiser_metadata(out)
    return out
