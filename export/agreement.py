"""End-to-end agreement of the served path (onnxruntime Registrar) with the torch path on
registration pairs: the same transform within 1e-3 on every pair (e.g. 20 simulated test pairs).

    .venv/bin/python -m export.agreement --checkpoint models/ugp_compact.pt \
        --model ugp_core/assets/ugp_compact.onnx --data data/sim/hdl64 --split test --num-pairs 20

Both paths preprocess with ugp_core.preprocess and match with ugp_core.pipeline.coarse_to_fine;
only the encoder differs (torch vs the exported graph). Exit status 1 if any pair disagrees.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from export.checkpoint import load_checkpoint_model
from ugp_core.config import DEFAULT_ESTIMATOR, ESTIMATORS
from ugp_core.data import PairDataset, split_sequences
from ugp_core.data.pairs import evenly_spaced
from ugp_core.metrics import is_registered, registration_errors
from ugp_core.model import register_pair_torch_detailed
from ugp_core.pipeline import Registrar

TRANSFORM_TOLERANCE = 1e-3  # max abs difference of the 4x4 entries (rotation, metres)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="ONNX pipeline vs torch path on registration pairs."
    )
    parser.add_argument(
        "--checkpoint", required=True, help="the checkpoint the ONNX model was exported from"
    )
    parser.add_argument("--model", required=True, help="exported ONNX model")
    parser.add_argument(
        "--data", default="data/sim/hdl64", help="KITTI-layout root with splits.json"
    )
    parser.add_argument("--split", default="test")
    parser.add_argument("--distance", type=float, default=10.0)
    parser.add_argument("--num-pairs", type=int, default=20)
    parser.add_argument("--estimator", choices=ESTIMATORS, default=DEFAULT_ESTIMATOR)
    args = parser.parse_args(argv)

    model = load_checkpoint_model(args.checkpoint).model
    registrar = Registrar(args.model)
    dataset = PairDataset(split_sequences(Path(args.data), args.split), args.distance)
    differences, registered = [], {"onnx": 0, "torch": 0}
    for item in tqdm(
        evenly_spaced(len(dataset), args.num_pairs), desc="onnx vs torch", unit="pair"
    ):
        pair = dataset.ground_truth(item)
        # Unrefined: the torch path has no ICP stage; this compares the encoders.
        served = registrar.register(
            pair.source, pair.target, estimator=args.estimator, refine=False
        )
        # The torch path runs with the ONNX model's config: an export may carry its own matching.
        reference = register_pair_torch_detailed(
            model, pair.source, pair.target, config=registrar.config, estimator=args.estimator
        )
        differences.append(float(np.abs(served.transform - reference.transform).max()))
        for name, transform in (("onnx", served.transform), ("torch", reference.transform)):
            registered[name] += bool(is_registered(*registration_errors(transform, pair.transform)))
    differences = np.array(differences)
    agreeing = int(np.sum(differences <= TRANSFORM_TOLERANCE))
    print(
        f"{len(differences)} pairs ({args.split}, {args.distance:g} m): {agreeing} agree within "
        f"{TRANSFORM_TOLERANCE:g} (max |dT| {differences.max():.2e}, median "
        f"{np.median(differences):.2e}); registered: onnx {registered['onnx']}, torch "
        f"{registered['torch']}"
    )
    return 0 if agreeing == len(differences) else 1


if __name__ == "__main__":
    sys.exit(main())
