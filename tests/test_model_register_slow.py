"""Overfit ONE synthetic pair, then register it through the end-to-end torch path."""

import dataclasses

import numpy as np
import pytest
import torch

from helpers.model_scenes import scan_pair, tiny_config
from ugp_core.geometry import rotation_angle_deg
from ugp_core.model import UGP, UGPLoss, make_pair_batch, register_pair_torch_detailed
from ugp_core.model.supervision import build_pair_supervision
from ugp_core.preprocess import preprocess_cloud

pytestmark = pytest.mark.torch


@pytest.mark.slow
def test_overfit_one_pair_then_register():
    config = tiny_config(
        init_dim=16, group_norm=8, fine_dim=32, hidden_dim=32, num_heads=4, coarse_dim=32
    )
    config = dataclasses.replace(config, loss=dataclasses.replace(config.loss, num_fine_targets=64))
    src_points, tgt_points, transform = scan_pair(
        7, num_points=3000, radius=20.0, offset=6.0, yaw=0.7
    )
    src = preprocess_cloud(src_points, config.preprocess)
    tgt = preprocess_cloud(tgt_points, config.preprocess)
    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    model = UGP(config)
    criterion = UGPLoss(config.loss)
    num_steps = 200
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    # Decay to 1/20 of the rate: a one-pair overfit at a fixed high rate keeps hopping between
    # near-solutions (the sampled point-matching targets change every 10 steps).
    schedule = torch.optim.lr_scheduler.ExponentialLR(optimizer, gamma=0.05 ** (1 / num_steps))
    history = []
    for step in range(num_steps):
        if step % 10 == 0:  # fresh point-matching targets, as a training loop draws them
            batch = make_pair_batch(
                src, tgt, transform, build_pair_supervision(src, tgt, transform, config.loss, rng)
            )
        losses = criterion(model(batch), batch)
        optimizer.zero_grad()
        losses["loss"].backward()
        optimizer.step()
        schedule.step()
        history.append(float(losses["loss"].detach()))
    assert np.mean(history[-20:]) < 0.7 * np.mean(history[:20])

    result = register_pair_torch_detailed(model, src_points, tgt_points)
    rre = rotation_angle_deg(result.transform[:3, :3].T @ transform[:3, :3])
    rte = np.linalg.norm(result.transform[:3, 3] - transform[:3, 3])
    assert rre < 5.0 and rte < 2.0, (rre, rte, result.num_inliers)
    assert result.num_inliers >= 50
