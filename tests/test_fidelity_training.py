"""Issue 16, the training side: partial batches, the NN warm-up boundary, the
previous-epoch bank, and statistics that never count zero padding."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from src.data.sampling_order import EpochBatches
from src.data.series import SeriesSet
from src.data.standardise import channel_stats, standardise
from tests.conftest import compose_cfg
from tests.test_train import _fit


def _epoch(n: int, batch: int, drop_last: bool, world: int = 1, rank: int = 0
           ) -> list[list[int]]:
    batches = EpochBatches(n, batch, drop_last=drop_last, seed=0, rank=rank, world_size=world)
    batches.set_epoch(0)
    return [[i for _, _, i in b] for b in batches]


def test_partial_batches_of_two_or_more_are_kept_as_the_reference_does():
    # Manipulation-like: 100 train series, batch 8 -> 12 full batches and a partial one of 4.
    kept = _epoch(100, 8, drop_last=False)
    assert len(kept) == len(EpochBatches(100, 8, False, 0)) == 13
    assert [len(b) for b in kept] == [8] * 12 + [4]
    assert sorted(i for b in kept for i in b) == list(range(100))  # every series, once
    assert len(_epoch(100, 8, drop_last=True)) == 12  # the old behaviour, as an option
    # A tail of one series has no negatives: dropped either way.
    assert [len(b) for b in _epoch(97, 8, drop_last=False)] == [8] * 12
    # Two ranks stay in step: partial rounds are dropped by the DataModule (drop_last=True).
    assert [len(_epoch(100, 8, True, world=2, rank=r)) for r in (0, 1)] == [6, 6]


def test_steps_per_epoch_follow_the_partial_batch_rule_in_training():
    # BasicMotions: 40 series, batch 12 -> 3 full batches + a partial one of 4.
    _, _, kept = _fit(["dataset.batch_size=12", "model.bank.warmup_epochs=100"], steps=8)
    _, _, dropped = _fit(["dataset.batch_size=12", "model.bank.warmup_epochs=100",
                          "drop_last=true"], steps=8)
    assert [e for e, _ in kept] == [0, 0, 0, 0, 1, 1, 1, 1]
    assert [e for e, _ in dropped] == [0, 0, 0, 1, 1, 1, 2, 2]


@pytest.mark.parametrize("rule,first", [("paper", 3), ("reference", 2)])
def test_the_nn_positive_starts_at_the_warmup_boundary_of_each_rule(rule, first):
    # BasicMotions, batch 8: 5 steps per epoch; p = 1 so every active step replaces.
    system, _, rows = _fit(["model.bank.warmup_epochs=3", "model.bank.p=1.0",
                            f"model.bank.warmup={rule}"], steps=25)
    assert system.nn_start_epoch == first
    assert [f for e, f in rows if e < first] == [0.0] * (5 * first)
    assert [f for e, f in rows if e >= first] == [1.0] * (25 - 5 * first)


def test_previous_epoch_bank_holds_the_crops_written_during_the_last_epoch():
    system, _, rows = _fit(["model.bank.mode=previous_epoch", "model.bank.warmup_epochs=1",
                            "model.bank.p=1.0"], steps=10)
    # One epoch of 5 batches of 8 covers all 40 series; at its end the staging table
    # became the bank, and from epoch 1 on the NN positive replaced every positive.
    assert bool(system.bank.filled.all()) and bool(system.staging.filled.all())
    assert [f for e, f in rows if e == 0] == [0.0] * 5
    assert [f for e, f in rows if e == 1] == [1.0] * 5
    # The last epoch end copied the staging table (written with this epoch's weights).
    torch.testing.assert_close(system.bank.values, system.staging.values, rtol=0, atol=0)


def test_a_previous_epoch_bank_is_not_the_train_set_reencoded():
    from src.models.represent import encode_set

    system, dm, _ = _fit(["model.bank.mode=previous_epoch", "model.bank.warmup_epochs=100"],
                         steps=5)
    whole = torch.from_numpy(encode_set(system.encoder, dm.train_set, 64))
    assert not torch.allclose(system.bank.values, whole)  # positive crops, not whole series


def test_statistics_never_count_zero_padding_and_padding_stays_zero():
    rng = np.random.default_rng(0)
    valid = [rng.normal(3.0, 2.0, size=(t, 2)) for t in (5, 9, 7)]
    padded = [np.vstack([x, np.zeros((10 - len(x), 2))]) for x in valid]
    s = SeriesSet(padded, None, [], source="padded")
    mean, std = channel_stats(s, zero_padding=True)
    allvalid = np.concatenate(valid)
    np.testing.assert_allclose(mean, allvalid.mean(0), rtol=1e-12)
    np.testing.assert_allclose(std, allvalid.std(0), rtol=1e-12)
    assert not np.allclose(channel_stats(s)[0], mean)  # counting the zeros moves the mean
    z = standardise(s, mean, std, zero_padding=True)
    for x, t in zip(z.series, (5, 9, 7), strict=True):
        assert np.all(x[t:] == 0.0) and np.all(x[:t] != 0.0)
    np.testing.assert_allclose(np.concatenate([x[:t] for x, t in zip(z.series, (5, 9, 7),
                                                                         strict=True)]).std(0),
                               1.0, rtol=1e-5)


@pytest.mark.parametrize("dataset,padding", [("wmr", True), ("qcat", True), ("qcat6", True),
                                             ("manipulation", False), ("putany", False)])
def test_published_std_files_are_used_as_published_by_default(dataset, padding):
    cfg = compose_cfg([f"dataset={dataset}"]).dataset
    assert cfg.standardise is False and cfg.zero_padding is padding
    for bundled in ("basicmotions", "japanesevowels", "uci_robot"):
        assert compose_cfg([f"dataset={bundled}"]).dataset.standardise is True
