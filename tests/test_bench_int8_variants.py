"""Node selection of bench/int8_variants on the bundled model: the groups kept fp32 (whose int8
outputs lose the features) must exist under those names, or the "mixed" variants would silently
quantise them."""

import onnx
import pytest

from bench import int8_variants
from ugp_core.assets import bundled_model_path


@pytest.fixture(scope="module")
def model() -> onnx.ModelProto:
    return onnx.load(str(bundled_model_path()))


def test_weight_nodes_have_initializer_weights(model):
    weights = {initializer.name for initializer in model.graph.initializer}
    by_name = {node.name: node for node in model.graph.node}
    names = int8_variants.weight_nodes(model)
    assert names
    for name in names:
        node = by_name[name]
        assert node.op_type in int8_variants.QUANTISED_OPS and node.input[1] in weights


def test_fp32_groups_exist_and_stay_out_of_the_mixed_set(model):
    names = int8_variants.weight_nodes(model)
    groups = int8_variants.node_groups(names)
    for group in int8_variants.FP32_GROUPS:
        assert group in groups
    mixed = int8_variants.mixed_nodes(model)
    kept = [name for name in names if name.startswith(int8_variants.FP32_GROUPS)]
    assert kept and mixed
    assert set(mixed) | set(kept) == set(names) and not set(mixed) & set(kept)


def test_node_groups_drop_repeat_indices():
    groups = int8_variants.node_groups(
        ["/encoder/stages.2.1/unary1/MatMul", "/encoder/stages.0.0/unary2/Gemm", "/a/b_1/Gemm"]
    )
    assert groups == {
        "/encoder/stages": ["/encoder/stages.2.1/unary1/MatMul", "/encoder/stages.0.0/unary2/Gemm"],
        "/a/b_1": ["/a/b_1/Gemm"],
    }
