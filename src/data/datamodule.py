"""LightningDataModule: standardised splits, ragged batching, seeded view sampling."""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from src.data.batch import SeriesBatch, pad_series
from src.data.packed import is_packed
from src.data.packed import prepare as prepare_packed
from src.data.sampling_order import EpochBatches, step_generator
from src.data.series import DataError, SeriesSet, Splits
from src.data.standardise import channel_stats, standardise, to_float32

log = logging.getLogger(__name__)


class _Identity(Dataset):
    """Hands the batch sampler's items straight to the collate function."""

    def __init__(self, n: int):
        self.n = n

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, item):
        return item


def collate(series_set: SeriesSet, index: list[int]) -> SeriesBatch:
    """Batch the series at `index` of a set: right zero padding plus lengths."""
    x, lengths = pad_series([series_set.series[i] for i in index])
    labels = (torch.as_tensor(series_set.labels[index]) if series_set.labels is not None
              else torch.full((len(index),), -1, dtype=torch.int64))
    return SeriesBatch(x=x, lengths=lengths, labels=labels, index=torch.as_tensor(index))


class SeriesDataModule(L.LightningDataModule):
    """Loads a dataset's splits, standardises each channel with train statistics (float64
    mean/std (C,); the splits become float32, with standardise=False too), and serves
    shuffled training batches turned into views by `view_sampler(batch, generator, pool)`
    (if given; pool is the standardised train set, for samplers that draw from it).

    Shuffling and view sampling are functions of (seed, epoch, batch) (see
    src.data.sampling_order), so a resumed run replays an uninterrupted one exactly; under
    DDP each rank draws its own batches of `batch_size`.

    drop_last: False (default, as the reference) keeps an epoch's last partial batch when it
    holds >= 2 series (a batch of one has no negatives); True drops it. Under DDP partial
    batches are always dropped, so that every rank takes the same number of steps.
    zero_padding: the series are zero-padded at the end (published fixed-length files):
    trailing all-zero steps stay out of the statistics and stay zero when standardised.
    A packed store's splits (dataset=packed, src.data.packed) stay on disk: statistics in
    one streaming pass, each series standardised as a batch reads it, with the same numbers.
    num_workers: DataLoader processes collating the training batches (0: in this process).
    The memory of the worst training step on this module's batches is estimated by the
    system's setup (src.systems.memory_budget.check_memory), before the first step.
    """

    def __init__(self, loader: Callable[[], Splits], batch_size: int, eval_batch_size: int,
                 seed: int, standardise: bool = True,
                 view_sampler: Callable[..., Any] | None = None, drop_last: bool = False,
                 zero_padding: bool = False, num_workers: int = 0):
        super().__init__()
        self.num_workers = num_workers
        self.loader = loader
        self.batch_size = batch_size
        self.eval_batch_size = eval_batch_size
        self.do_standardise = standardise
        self.drop_last = drop_last
        self.zero_padding = zero_padding
        self.view_sampler = view_sampler
        self.seed = seed
        self.batches: EpochBatches | None = None
        self._resume_step: int | None = None
        self.splits: Splits | None = None
        self.mean: np.ndarray | None = None
        self.std: np.ndarray | None = None

    def setup(self, stage: str | None = None) -> None:
        if self.splits is not None:
            return
        raw = self.loader()
        if is_packed(raw):  # out-of-core: streaming statistics, standardised as read
            raw, self.mean, self.std = prepare_packed(raw, self.do_standardise,
                                                      self.zero_padding)
        elif self.do_standardise:
            self.mean, self.std = channel_stats(raw.train, self.zero_padding)
            raw = Splits(standardise(raw.train, self.mean, self.std, self.zero_padding),
                         standardise(raw.test, self.mean, self.std, self.zero_padding),
                         raw.skipped)
        else:  # float32 as standardise() returns; a value beyond its range is refused
            raw = Splits(to_float32(raw.train), to_float32(raw.test), raw.skipped)
        self.splits = raw
        need = getattr(self.view_sampler, "min_length", 1)
        short = np.nonzero(raw.train.lengths < need)[0]
        if short.size:
            i = int(short[0])
            raise DataError(
                f"{raw.train.source}: series {raw.train.name(i)} has length "
                f"{raw.train.lengths[i]}; the view sampler needs at least {need} steps "
                f"({short.size} series are too short)"
            )
        if self.batch_size > len(raw.train):
            warnings.warn(f"batch_size {self.batch_size} > {len(raw.train)} train series; "
                          f"using {len(raw.train)}", stacklevel=2)
            self.batch_size = len(raw.train)

    @property
    def train_set(self) -> SeriesSet:
        assert self.splits is not None, "call setup() first"
        return self.splits.train

    @property
    def test_set(self) -> SeriesSet:
        assert self.splits is not None, "call setup() first"
        return self.splits.test

    @property
    def n_channels(self) -> int:
        return self.train_set.n_channels

    def _train_collate(self, items: list[tuple[int, int, int]]) -> Any:
        epoch, k = items[0][0], items[0][1]
        batch = collate(self.train_set, [i for _, _, i in items])
        if self.view_sampler is None:
            return batch
        rank = self.batches.rank if self.batches is not None else 0
        generator = step_generator(self.seed, 1, epoch, k, rank)
        return self.view_sampler(batch, generator, self.train_set)

    def train_dataloader(self) -> DataLoader:
        n = len(self.train_set)
        trainer = getattr(self, "trainer", None)
        rank = trainer.global_rank if trainer is not None else 0
        world = trainer.world_size if trainer is not None else 1
        self.batches = EpochBatches(n, self.batch_size,
                                    drop_last=(self.drop_last or world > 1)
                                    and n > self.batch_size * world,
                                    seed=self.seed, rank=rank, world_size=world)
        if self._resume_step is not None:
            self.batches.resume_at(self._resume_step)
        return DataLoader(_Identity(n), batch_sampler=self.batches,
                          collate_fn=self._train_collate, num_workers=self.num_workers,
                          persistent_workers=self.num_workers > 0)

    def state_dict(self) -> dict[str, Any]:
        """The position in the batch order (global step), the channel count and the
        standardisation stats (C,) as float64 tensors (full precision: from_run and src.encode
        standardise with them) and the channel names."""
        trainer = getattr(self, "trainer", None)
        return {"global_step": trainer.global_step if trainer is not None else 0,
                "seed": self.seed, "n_channels": self.n_channels,
                "mean": None if self.mean is None else torch.from_numpy(self.mean),
                "std": None if self.std is None else torch.from_numpy(self.std),
                # the train set's column names (None for arrays without names): src.encode
                # selects a new file's columns by these
                "channel_names": getattr(self.train_set, "channels", None)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get("seed", self.seed) != self.seed:
            raise ValueError(f"checkpoint was trained with seed {state['seed']}, "
                             f"this run has seed {self.seed}")
        self._resume_step = int(state["global_step"])
        if self.batches is not None:
            self.batches.resume_at(self._resume_step)
