"""Seconds per training iteration (forward + loss + backward + Adam step of ONE pair) of a config.

    .venv/bin/python -m bench.bench_model_step --config compact --data data/sim/hdl64 --pairs 5

Pairs: simulated 64-beam scans 10 m apart (the main training protocol), preprocessed and
supervised once outside the timed region (the training loop does that in data workers).
Prints per-iteration wall and process CPU seconds and their medians; on a shared machine the CPU
time is the stable number (wall = CPU / threads only when nothing else runs).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from ugp_core.config import get_config
from ugp_core.data import PairDataset, split_sequences
from ugp_core.model import UGP, UGPLoss, make_pair_batch
from ugp_core.model.supervision import build_pair_supervision
from ugp_core.preprocess import preprocess_cloud


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="compact")
    parser.add_argument("--data", default="data/sim/hdl64")
    parser.add_argument("--split", default="train")
    parser.add_argument("--distance", type=float, default=10.0)
    parser.add_argument("--pairs", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=2, help="timed iterations per pair")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    config = get_config(args.config)
    dataset = PairDataset(split_sequences(args.data, args.split), distance=args.distance)
    rng = np.random.default_rng(0)
    picks = rng.choice(len(dataset), size=min(args.pairs, len(dataset)), replace=False)
    torch.manual_seed(0)
    model = UGP(config)
    criterion = UGPLoss(config.loss)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4, weight_decay=1e-6)
    walls, cpus = [], []
    for index in picks:
        pair = dataset[int(index)]
        src = preprocess_cloud(pair.source, config.preprocess)
        tgt = preprocess_cloud(pair.target, config.preprocess)
        batch = make_pair_batch(
            src,
            tgt,
            pair.transform,
            build_pair_supervision(src, tgt, pair.transform, config.loss, rng),
        )
        for repeat in range(args.repeats + 1):  # the first run warms allocator caches
            wall, cpu = time.perf_counter(), time.process_time()
            losses = criterion(model(batch), batch)
            optimizer.zero_grad()
            losses["loss"].backward()
            optimizer.step()
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            if repeat:
                walls.append(wall)
                cpus.append(cpu)
        print(
            f"pair {int(index)}: N0 {len(src.pyramid.points[0])}/{len(tgt.pyramid.points[0])} M "
            f"{len(src.superpoints)}/{len(tgt.superpoints)} fine targets "
            f"{len(batch.fine_node_corr)} wall {wall:.2f} s cpu {cpu:.2f} s"
        )
    params = sum(p.numel() for p in model.parameters())
    print(
        f"{args.config}: {params / 1e6:.2f} M params, threads {args.threads}: "
        f"median wall {np.median(walls):.2f} s, median cpu {np.median(cpus):.2f} s per iteration"
    )


if __name__ == "__main__":
    main()
