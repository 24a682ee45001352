"""Typed training settings (optimiser, schedule, data, augmentation, cadence), torch-free.

The network/preprocessing/loss side of a run is a `ugp_core.config.UGPConfig`; this module holds
what only training needs. Both are stored in every checkpoint (`to_dict()`), and `--resume` takes
them from the checkpoint, never from the command line, so a resumed run cannot silently change.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from ugp_core.data.augment import AugmentConfig
from ugp_core.data.synthetic_pairs import SyntheticPairConfig


@dataclass(frozen=True)
class TrainConfig:
    """One training run's settings (the CLI overrides a few of them, see
    ugp_core.commands.train)."""

    learning_rate: float = 1e-4  # Adam, paper
    weight_decay: float = 1e-6  # Adam L2 term, paper
    # Step schedule (GeoTransformer KITTI decays x0.95 once per epoch of ~1.3k pairs; we step on
    # iterations because a CPU run is a fraction of an epoch-count budget).
    lr_decay: float = 0.95
    lr_decay_every: int = 1000  # iterations
    max_iterations: int = 100_000  # the run normally stops on --max-minutes first
    pair_distance: float = 10.0  # metres between the scans of a training pair (paper protocol)
    # Set: train on pairs simulated on demand (ugp_core.data.synthetic_pairs: every sensor and
    # distance, a new world each pair) and validate on its fixed mixed set, not on a data root.
    synthetic: SyntheticPairConfig | None = None
    val_worlds_per_sensor: int = 1  # synthetic: worlds of each sensor in the mixed validation
    # ugp_core.data.augment: full-circle yaw + small tilt + shift on one cloud, common scale
    # 0.8-1.2, clipped noise; the GT transform is updated exactly.
    augmentation: AugmentConfig = field(default_factory=AugmentConfig)
    val_pairs: int = 20  # fixed, evenly spaced subset of the val split
    val_every: int = 500  # iterations between validations
    log_every: int = 10  # iterations between JSONL train records
    checkpoint_minutes: float = 5.0  # wall-clock minutes between last.pt writes
    # Measured for compact on simulated hdl64 pairs at 10 m (~125k points a scan), 2 shared cores,
    # OMP_WAIT_POLICY=PASSIVE (set by `ugp train`): 1 worker + 2 threads 3.4 s/it with 0.02 s of
    # data wait; 0 workers 4.2 s/it (0.5 s/it of preprocessing in the loop); 1 worker + 1 thread
    # 4.4 s/it. Without PASSIVE, 2 threads on a loaded machine took 43 s/it. On the `standard`
    # set (data/sim/hdl64, 181 train pairs) with other jobs running (load ~3): median 4.3 s/it.
    num_workers: int = 1  # DataLoader worker processes (preprocessing overlaps the step)
    torch_threads: int = 2  # intra-op threads of the training process
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("lr_decay_every", "max_iterations", "val_every", "log_every", "torch_threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.num_workers < 0 or self.val_pairs < 0:
            raise ValueError("num_workers and val_pairs must be >= 0")
        if not self.checkpoint_minutes > 0:
            raise ValueError(f"checkpoint_minutes must be > 0, got {self.checkpoint_minutes}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        data = dict(data)
        augmentation = dict(data.pop("augmentation"))
        augmentation["scale_range"] = tuple(augmentation["scale_range"])
        augmentation = AugmentConfig(**augmentation)
        synthetic = data.pop("synthetic", None)
        synthetic = None if synthetic is None else SyntheticPairConfig.from_dict(synthetic)
        return cls(augmentation=augmentation, synthetic=synthetic, **data)

    def replace(self, **changes: Any) -> TrainConfig:
        """Copy with the given fields changed (None values are ignored: unset CLI options)."""
        return dataclasses.replace(self, **{k: v for k, v in changes.items() if v is not None})


# One pair per iteration for both: the model is per-pair (GeoTransformer batch size 1).
TRAIN_CONFIGS: dict[str, TrainConfig] = {
    # ~3.5 s/it: a validation of 20 pairs (~2.5 s each) every 300 its costs ~5 % of the run.
    "compact": TrainConfig(val_every=300),
    "paper": TrainConfig(val_every=1000),
}
# Data recipes: "paper" trains on a data root's train split at pair_distance (train at 10 m, test
# at 10-40 m); "product" on the simulated stream of every sensor and distance we serve.
RECIPES = ("paper", "product")


def get_train_config(name: str, recipe: str = "paper") -> TrainConfig:
    """Training settings that go with the model config of the same name ("compact", "paper")."""
    if name not in TRAIN_CONFIGS:
        raise KeyError(f"unknown training config {name!r}; known: {sorted(TRAIN_CONFIGS)}")
    if recipe not in RECIPES:
        raise KeyError(f"unknown data recipe {recipe!r}; known: {list(RECIPES)}")
    config = TRAIN_CONFIGS[name]
    if recipe == "product":
        # 56 mixed validation pairs (7 sensors x 2 worlds x 10/20/30/40 m) take ~70 s on
        # 2 idle cores: every 400 its (~25 min) costs ~5 % of the run.
        config = config.replace(
            synthetic=SyntheticPairConfig(), val_every=400, val_worlds_per_sensor=2
        )
    return config
