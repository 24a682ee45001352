"""The torch Dataset of training steps: iteration -> augmented, preprocessed, supervised pair.

All the numpy work of a step (augmentation, `ugp_core.preprocess.preprocess_cloud` on both clouds,
`ugp_core.model.supervision.build_pair_supervision`) runs in `__getitem__`, i.e. in the DataLoader
worker processes, so it overlaps the forward/backward of the previous step. The item is indexed by
the ITERATION, not the pair: `pair_order` maps it to the pair and to the augmentation seed, which
makes the data stream of a resumed run identical to an uninterrupted one.
"""

from __future__ import annotations

import signal
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from ugp_core.config import UGPConfig
from ugp_core.data import AugmentConfig, RegistrationPair, augment_pair
from ugp_core.model import PairBatch, make_pair_batch
from ugp_core.model.supervision import build_pair_supervision
from ugp_core.preprocess import preprocess_cloud

from .pair_order import IterationSampler, augmentation_rng, pair_index_at


@dataclass(frozen=True)
class TrainingStep:
    iteration: int
    pair_index: int  # index into the training pairs
    batch: PairBatch


class TrainingSteps(Dataset):
    """Dataset over iterations; pairs: an indexable of un-augmented RegistrationPairs (e.g. a
    PairDataset built with augment=None: augmentation is drawn here, per iteration)."""

    def __init__(
        self,
        pairs: Sequence[RegistrationPair],
        config: UGPConfig,
        augmentation: AugmentConfig | None,
        seed: int,
    ) -> None:
        if len(pairs) == 0:
            raise ValueError("the training set has no pairs")
        self.pairs = pairs
        self.config = config
        self.augmentation = augmentation
        self.seed = int(seed)

    def __len__(self) -> int:
        # Iterations are unbounded; the sampler decides which ones are drawn.
        return np.iinfo(np.int64).max

    def __getitem__(self, iteration: int) -> TrainingStep:
        # An unbounded stream (SyntheticPairs) has no epochs: iteration k trains on its pair k.
        if getattr(self.pairs, "indexed_by_iteration", False):
            pair_index = int(iteration)
        else:
            pair_index = pair_index_at(iteration, len(self.pairs), self.seed)
        pair = self.pairs[pair_index]
        rng = augmentation_rng(iteration, self.seed)
        if self.augmentation is not None:
            pair = augment_pair(pair, rng, self.augmentation)
        src = preprocess_cloud(pair.source, self.config.preprocess)
        tgt = preprocess_cloud(pair.target, self.config.preprocess)
        supervision = build_pair_supervision(src, tgt, pair.transform, self.config.loss, rng)
        batch = make_pair_batch(src, tgt, pair.transform, supervision)
        return TrainingStep(iteration, pair_index, batch)


def _unbatched(item: TrainingStep) -> TrainingStep:
    return item


def _init_worker(_worker_id: int) -> None:
    # Ctrl-C goes to the whole process group: workers ignore it so that the main process can
    # finish its step and checkpoint while the loader is still alive.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # One thread per worker: the main process already uses the cores for the forward/backward.
    torch.set_num_threads(1)


def training_loader(steps: TrainingSteps, start: int, stop: int, num_workers: int) -> DataLoader:
    """Loader over iterations [start, stop): one TrainingStep per item, in order."""
    return DataLoader(
        steps,
        batch_size=None,
        sampler=IterationSampler(start, stop),
        num_workers=num_workers,
        collate_fn=_unbatched,
        worker_init_fn=_init_worker if num_workers > 0 else None,
        prefetch_factor=2 if num_workers > 0 else None,
        persistent_workers=False,
    )
