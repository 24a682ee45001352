r"""`ugp train`: train a UGP model, or export a trained checkpoint's weights for shipping.

    ugp train --config compact --data data/sim/hdl64 --out runs/compact --max-minutes 90
    ugp train --config compact --recipe product --init-weights models/ugp_compact.pt \
        --out runs/product
    ugp train --out runs/compact --resume                 # continue runs/compact/last.pt exactly
    ugp train --export-weights runs/compact/best.pt models/ugp_compact.pt

RUN_DIR gets last.pt (every --checkpoint-minutes, at the end, on Ctrl-C), best.pt (best val RR),
validated/it_N.pt (each validation's checkpoint), log.jsonl and curves.png; see
ugp_core.train.trainer. Ctrl-C stops after the current iteration and checkpoints; a second Ctrl-C
aborts at once.
"""

from __future__ import annotations

import argparse
import os
import sys


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "train",
        help="train a UGP model on a KITTI-layout dataset, or export shipping weights",
        description="Train UGP (one pair per iteration, Adam + step LR, full-circle yaw "
        "augmentation) on the train split of a KITTI-layout root, validating RR on its val split.",
    )
    parser.add_argument(
        "--config",
        choices=("compact", "paper"),
        help="model + training preset (ugp_core.config / ugp_core.train.settings)",
    )
    parser.add_argument(
        "--data",
        metavar="DATA_ROOT",
        help="KITTI-layout root with splits.json, e.g. data/sim/hdl64 from `ugp dataset`",
    )
    parser.add_argument("--out", metavar="RUN_DIR", help="run directory (checkpoints, log, curves)")
    parser.add_argument(
        "--recipe",
        choices=("paper", "product"),
        default="paper",
        help="training data of a new run: 'paper' = the data root's train split at "
        "--distance; 'product' = pairs simulated on demand for every sensor and "
        "5-40 m (no --data needed), validated on a fixed mixed set",
    )
    parser.add_argument(
        "--init-weights",
        metavar="WEIGHTS",
        help="start a new run from a shipping weights file (its config wins)",
    )
    parser.add_argument(
        "--neighbor-limits",
        type=int,
        nargs="+",
        metavar="K",
        help="a new run's per-stage KPConv neighbour limits (one per pyramid stage), replacing "
        "its config's or the init weights' (e.g. from ugp_core.geometry."
        "calibrate_neighbor_limits); inference takes them from the exported model",
    )
    parser.add_argument(
        "--input-voxel-size",
        type=float,
        metavar="M",
        help="a new run's input grid (m; stage-0 points), coarser than the 0.3 m stage scale for "
        "a cheaper first stage; radii and KPConv sigmas keep the stage scale",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue RUN_DIR/last.pt (config and data root come from it)",
    )
    parser.add_argument("--max-iterations", type=int, help="stop at this iteration count (total)")
    parser.add_argument(
        "--max-minutes", type=float, help="stop (and checkpoint) after this many minutes"
    )
    parser.add_argument("--val-every", type=int, help="iterations between validations")
    parser.add_argument("--val-pairs", type=int, help="size of the fixed validation subset")
    parser.add_argument("--log-every", type=int, help="iterations between JSONL train records")
    parser.add_argument(
        "--checkpoint-minutes", type=float, help="minutes between last.pt writes (default 5)"
    )
    parser.add_argument(
        "--distance", type=float, dest="pair_distance", help="pair distance in metres (default 10)"
    )
    parser.add_argument("--num-workers", type=int, help="DataLoader worker processes (default 1)")
    parser.add_argument(
        "--threads", type=int, dest="torch_threads", help="torch threads (default 2)"
    )
    parser.add_argument("--seed", type=int, help="seed of init, data order and augmentation")
    parser.add_argument("--no-progress", action="store_true", help="no tqdm bar (log file only)")
    parser.add_argument(
        "--export-weights",
        nargs=2,
        metavar=("CHECKPOINT", "OUT"),
        help="write the weights-only shipping file (<= 20 MB) of a checkpoint and exit",
    )
    parser.set_defaults(func=run)


OVERRIDES = (
    "max_iterations",
    "val_every",
    "val_pairs",
    "log_every",
    "checkpoint_minutes",
    "pair_distance",
    "num_workers",
    "torch_threads",
    "seed",
)


def _export(checkpoint: str, out: str) -> int:
    from pathlib import Path

    from ugp_core.train.export_weights import export_weights

    summary = export_weights(checkpoint, out)
    size_mb = Path(out).stat().st_size / 2**20
    print(f"wrote {out} ({size_mb:.1f} MiB, {summary['num_parameters']:,} parameters)")
    print(
        f"iterations {summary['iteration']}, wall time {summary['wall_time_s'] / 3600:.2f} h "
        f"({summary['mean_s_per_iteration']:.2f} s/it incl. validation)"
    )
    best = summary.get("best_validation")
    if best:
        print(
            f"best validation (it {best['iteration']}, {best['num_pairs']} pairs): "
            f"RR {100 * best['RR']:.1f} %, RRE {best['RRE']:.2f} deg, RTE {best['RTE']:.2f} m, "
            f"PIR {best['PIR']:.3f}, IR {best['IR']:.3f}"
        )
    return 0


def run(args: argparse.Namespace) -> int:
    if args.export_weights:
        return _export(*args.export_weights)
    if args.resume and (args.neighbor_limits or args.input_voxel_size is not None):
        print(
            "ugp train: --neighbor-limits and --input-voxel-size are for a new run; a resumed run "
            "keeps its own",
            file=sys.stderr,
        )
        return 2
    needs_data = args.recipe == "paper" and args.data is None
    if args.out is None or (not args.resume and (args.config is None or needs_data)):
        print(
            "ugp train: need --out RUN_DIR and, for a new run, --config and (for --recipe paper) "
            "--data (or --export-weights CHECKPOINT OUT)",
            file=sys.stderr,
        )
        return 2
    # Set before torch (and its OpenMP runtime) loads: spinning OpenMP threads collapse when the
    # 2 cores are shared with the DataLoader worker or other jobs (measured on a loaded machine:
    # 43 s/it spinning vs 5 s/it passive for compact with 2 threads).
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    from ugp_core.train.launch import launch_training

    result = launch_training(
        args.out,
        data_root=args.data,
        config_name=args.config,
        resume=args.resume,
        overrides={name: getattr(args, name) for name in OVERRIDES},
        max_minutes=args.max_minutes,
        show_progress=not args.no_progress,
        recipe=args.recipe,
        init_weights=args.init_weights,
        neighbor_limits=tuple(args.neighbor_limits) if args.neighbor_limits else None,
        input_voxel_size=args.input_voxel_size,
    )
    best = result.progress.best_validation
    best_text = f", best val RR {100 * best['RR']:.1f} % at it {best['iteration']}" if best else ""
    print(
        f"stopped ({result.stopped_by}) at iteration {result.iteration} after "
        f"{result.progress.wall_time_s / 60:.1f} min{best_text}; checkpoint "
        f"{result.run_dir}/last.pt"
    )
    return 0
