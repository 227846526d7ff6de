"""Deterministic, resumable, rank-aware order of training batches.

Every random draw of training is a function of (seed, epoch, batch): the shuffle of epoch e
and the generator handed to the view sampler for batch k of epoch e. A run resumed from a
checkpoint at global step g therefore replays exactly what an uninterrupted run does, with
no generator state to save: it restarts at epoch g // batches_per_epoch, batch
g % batches_per_epoch.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import torch
from torch.utils.data import Sampler


def derived_seed(*keys: int) -> int:
    """A 63-bit seed derived from integer keys (numpy SeedSequence: well mixed, stable)."""
    return int(np.random.SeedSequence([int(k) for k in keys]).generate_state(2, np.uint64)[0]
               >> np.uint64(1))


def step_generator(*keys: int) -> torch.Generator:
    """A torch.Generator seeded from keys, e.g. (seed, stream, epoch, batch)."""
    return torch.Generator().manual_seed(derived_seed(*keys))


MIN_BATCH = 2  # series per batch: the triplet loss draws its negatives from the others


class EpochBatches(Sampler[list[tuple[int, int, int]]]):
    """Shuffled batches of `batch_size` train indices, the same on every run with this seed.

    With world_size ranks, each epoch's permutation is cut into world_size * batch_size
    blocks and rank r takes the r-th batch of each block (no index repeats within an epoch).
    A ragged tail is dropped when drop_last; otherwise it is the epoch's last batch when it
    holds at least MIN_BATCH series (a batch of one series has no batch negatives).
    Each yielded item is (epoch, batch_in_epoch, train_index) per series, so the collate
    function knows which generator to use. Lightning calls set_epoch before every epoch.
    """

    def __init__(self, n: int, batch_size: int, drop_last: bool, seed: int,
                 rank: int = 0, world_size: int = 1):
        self.n, self.batch_size, self.drop_last, self.seed = n, batch_size, drop_last, seed
        self.rank, self.world_size = rank, world_size
        self.epoch = 0
        self._resume: tuple[int, int] | None = None  # (epoch, batches already done in it)

    def __len__(self) -> int:
        per_round = self.batch_size * self.world_size
        full, tail = divmod(self.n, per_round)
        keep_tail = not self.drop_last and tail >= MIN_BATCH * self.world_size
        return max(1, full + keep_tail)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    @property
    def sampler(self) -> EpochBatches:
        """Lightning calls set_epoch on `dataloader.batch_sampler.sampler`: that is us."""
        return self

    def resume_at(self, global_step: int) -> None:
        """Continue as an uninterrupted run does after `global_step` optimiser steps: the
        epoch it falls in starts at the batch after the last one done."""
        self._resume = divmod(global_step, len(self))
        self.epoch = self._resume[0]

    def __iter__(self) -> Iterator[list[tuple[int, int, int]]]:
        perm = torch.randperm(self.n, generator=step_generator(self.seed, 0, self.epoch))
        per_round = self.batch_size * self.world_size
        start = 0
        if self._resume is not None and self._resume[0] == self.epoch:
            start, self._resume = self._resume[1], None
        for k in range(start, len(self)):
            block = perm[k * per_round:(k + 1) * per_round]
            mine = block[self.rank * self.batch_size:(self.rank + 1) * self.batch_size]
            if len(mine) == 0:
                continue
            yield [(self.epoch, k, int(i)) for i in mine]
