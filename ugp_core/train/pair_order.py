"""Which pair, and which augmentation seed, each training iteration uses.

Both are pure functions of (seed, iteration): epoch e = iteration // num_pairs visits the pairs in
the permutation drawn from default_rng((seed, e)), and iteration i augments with
default_rng((seed, AUGMENT_STREAM, i)). Resuming at iteration k therefore replays the exact data of
an uninterrupted run, with any number of DataLoader workers, and no sampler state to checkpoint.
"""

from __future__ import annotations

from collections.abc import Iterator
from functools import lru_cache

import numpy as np
from torch.utils.data import Sampler

# Separates the augmentation stream from the epoch-permutation stream of the same seed.
AUGMENT_STREAM = 1


@lru_cache(maxsize=4)
def epoch_permutation(seed: int, epoch: int, num_pairs: int) -> np.ndarray:
    """(num_pairs,) int64: the order in which epoch `epoch` visits the pairs."""
    return np.random.default_rng((seed, epoch)).permutation(num_pairs)


def pair_index_at(iteration: int, num_pairs: int, seed: int) -> int:
    """Index of the pair trained on at `iteration` (0-based)."""
    if num_pairs < 1:
        raise ValueError("the training set has no pairs")
    epoch, position = divmod(int(iteration), num_pairs)
    return int(epoch_permutation(int(seed), epoch, num_pairs)[position])


def augmentation_rng(iteration: int, seed: int) -> np.random.Generator:
    """The generator that draws iteration `iteration`'s augmentation."""
    return np.random.default_rng((int(seed), AUGMENT_STREAM, int(iteration)))


class IterationSampler(Sampler[int]):
    """Yields the iteration numbers start, start+1, ..., stop-1 (the dataset maps each to a
    pair)."""

    def __init__(self, start: int, stop: int) -> None:
        self.start = int(start)
        self.stop = int(stop)

    def __iter__(self) -> Iterator[int]:
        return iter(range(self.start, self.stop))

    def __len__(self) -> int:
        return max(0, self.stop - self.start)
