"""The assembled UGP model: shapes, gradients, per-cloud independence, export wrapper, configs."""

import dataclasses
import json

import pytest
import torch

from helpers.model_scenes import pair_inputs, tiny_config
from ugp_core.config import CONFIGS, UGPConfig
from ugp_core.model import (
    UGP,
    CloudEncoder,
    UGPLoss,
    cloud_tensors,
    encoder_arrays,
    make_pair_batch,
)

pytestmark = pytest.mark.torch


def build(config, seed=0):
    torch.manual_seed(seed)
    return UGP(config)


@pytest.mark.parametrize(
    "seed,num_points,radius", [(0, 1500, 12.0), (1, 2500, 18.0), (2, 900, 10.0)]
)
def test_shapes_for_varying_point_counts(seed, num_points, radius):
    config = tiny_config()
    model = build(config).eval()
    src, tgt, transform, sup = pair_inputs(config, seed, num_points, radius)
    batch = make_pair_batch(src, tgt, transform, sup)
    with torch.no_grad():
        out = model(batch)
    m, n = len(src.superpoints), len(tgt.superpoints)
    assert out.src_superpoint_feats.shape == (m, config.model.coarse_dim)
    assert out.tgt_superpoint_feats.shape == (n, config.model.coarse_dim)
    assert out.src_fine_feats.shape == (len(src.fine_points), config.model.fine_dim)
    assert out.tgt_fine_feats.shape == (len(tgt.fine_points), config.model.fine_dim)
    b, k = len(sup.fine_node_corr), config.preprocess.max_points_per_node
    assert out.fine_log_assignment.shape == (b, k + 1, k + 1)
    torch.testing.assert_close(out.src_superpoint_feats.norm(dim=1), torch.ones(m))
    assert (
        torch.isfinite(out.src_fine_feats).all() and torch.isfinite(out.fine_log_assignment).all()
    )


@pytest.mark.parametrize(
    "overrides,absent",
    [
        ({}, "cross_layers"),  # default: no cross-attention layers exist at all
        ({"cross_attention": True}, None),
        ({"use_bev": False}, "bev_encoder"),
        ({"progressive": False, "num_attention_layers": 2}, "cross_layers"),
    ],
)
def test_gradients_reach_every_parameter(overrides, absent):
    config = tiny_config(**overrides)
    model = build(config)
    src, tgt, transform, sup = pair_inputs(config, 0)
    batch = make_pair_batch(src, tgt, transform, sup)
    losses = UGPLoss(config.loss)(model(batch), batch)
    losses["loss"].backward()
    without_grad = [
        n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0
    ]
    assert without_grad == []
    if absent:
        assert not any(
            n.startswith(absent) or f".{absent}." in n for n, _ in model.named_parameters()
        )


def test_cross_attention_switch_couples_the_clouds():
    src, tgt, transform, sup = pair_inputs(tiny_config(), 0)
    other = pair_inputs(tiny_config(), 5)[1]  # a different target cloud
    for cross in (False, True):
        model = build(tiny_config(cross_attention=cross)).eval()
        with torch.no_grad():
            (a1, f1), _ = model.encode_pair(cloud_tensors(src), cloud_tensors(tgt))
            (a2, f2), _ = model.encode_pair(cloud_tensors(src), cloud_tensors(other))
        changed = (a1 - a2).abs().max().item()
        if cross:
            assert changed > 1e-3 and (f1 - f2).abs().max() > 1e-4
        else:
            assert changed == 0 and torch.equal(f1, f2)


def test_per_cloud_encoder_matches_pair_forward_and_flat_export_wrapper():
    config = tiny_config()
    model = build(config).eval()
    src, tgt, _, _ = pair_inputs(config, 1)
    with torch.no_grad():
        (sp_pair, fine_pair), _ = model.encode_pair(cloud_tensors(src), cloud_tensors(tgt))
        flat = [torch.from_numpy(a) for a in encoder_arrays(src)]
        sp_flat, fine_flat = CloudEncoder(model)(*flat)
    torch.testing.assert_close(sp_flat, sp_pair)
    torch.testing.assert_close(fine_flat, fine_pair)
    with pytest.raises(ValueError):
        CloudEncoder(build(tiny_config(cross_attention=True)))


def test_config_round_trip_and_preset_sizes():
    for config in CONFIGS.values():
        assert UGPConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config
    paper = sum(p.numel() for p in UGP(CONFIGS["paper"]).parameters())
    compact = sum(p.numel() for p in UGP(CONFIGS["compact"]).parameters())
    assert 20e6 < paper < 30e6  # reference widths (~27 M in the paper)
    assert compact * 4 <= 20e6  # shipped float32 weights <= 20 MB
    with pytest.raises(ValueError):
        UGPConfig.from_dict({**CONFIGS["compact"].to_dict(), "model": {"bogus": 1}})


def test_kernels_follow_the_stage_scale_not_the_input_grid():
    base = CONFIGS["compact"]
    pyramid = dataclasses.replace(base.preprocess.pyramid, input_voxel_size=0.5)
    coarse = base.replace(preprocess=dataclasses.replace(base.preprocess, pyramid=pyramid))
    assert UGPConfig.from_dict(json.loads(json.dumps(coarse.to_dict()))) == coarse
    for a, b in zip(UGP(base).encoder.kernels, UGP(coarse).encoder.kernels, strict=True):
        assert (a.radius, a.sigma) == (b.radius, b.sigma)
        torch.testing.assert_close(a.kernel, b.kernel)
    assert UGP(coarse).encoder.kernels[0].sigma == pytest.approx(base.model.sigma_scale * 0.3)
