"""TS-Rep view sampling invariants over many draws."""

from __future__ import annotations

import torch

from src.data.batch import SeriesBatch, pad_series
from src.sampling.tsrep import TSRepSampler


def _batch(lengths: list[int]) -> SeriesBatch:
    # Channel 0 holds the series number, channel 1 the step: crops can be traced back.
    series = [torch.stack([torch.full((t,), float(i)), torch.arange(t, dtype=torch.float32)], 1)
              for i, t in enumerate(lengths)]
    x, lens = pad_series(series)
    n = len(lengths)
    return SeriesBatch(x, lens, torch.zeros(n, dtype=torch.long), torch.arange(n))


def _draws(n: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    sampler = TSRepSampler(0.3, 0.7)
    for _ in range(n):
        b = int(torch.randint(2, 9, (1,), generator=g))
        lengths = torch.randint(2, 120, (b,), generator=g).tolist()
        batch = _batch(lengths)
        yield sampler, batch, sampler(batch, g)


def test_anchor_and_positive_are_disjoint_adjacent_and_cover_each_series():
    anchor_first_seen = {True: 0, False: 0}
    for _, batch, v in _draws(300):
        b = len(batch)
        for i in range(b):
            sa, la = int(v.start[i]), int(v.lengths[i])
            sp, lp = int(v.start[b + i]), int(v.lengths[b + i])
            t = int(batch.lengths[i])
            assert la >= 1 and lp >= 1
            assert la + lp == t  # cover, no overlap
            assert {sa, sp} == {0, min(sa, sp) + (la if sa == 0 else lp)}
            assert (sa + la == sp) or (sp + lp == sa)  # adjacent
            anchor_first_seen[sa == 0] += 1
    assert min(anchor_first_seen.values()) > 100  # both orders occur


def test_positive_length_bounds_and_one_length_per_batch():
    for sampler, batch, v in _draws(300):
        b = len(batch)
        m = int(batch.lengths.min())
        lo, hi = max(1, int(0.3 * m)), max(max(1, int(0.3 * m)), min(int(0.7 * m), m - 1))
        l_pos = v.lengths[b:2 * b]
        assert (l_pos == l_pos[0]).all()
        assert lo <= int(l_pos[0]) <= hi
        assert sampler.positive_length_range(m) == (lo, hi)
    assert TSRepSampler(0.3, 0.7).positive_length_range(100) == (30, 70)


def test_positive_length_reaches_both_ends_of_the_range():
    sampler = TSRepSampler(0.3, 0.7)
    g = torch.Generator().manual_seed(3)
    batch = _batch([10, 10, 10])
    drawn = {int(sampler(batch, g).lengths[3]) for _ in range(400)}
    assert drawn == {3, 4, 5, 6, 7}


def test_negatives_come_from_every_series_with_length_l_pos():
    for _, batch, v in _draws(200):
        b = len(batch)
        l_pos = int(v.lengths[b])
        neg = slice(2 * b, 3 * b)
        assert v.source[neg].tolist() == list(range(b))
        assert (v.lengths[neg] == l_pos).all()
        assert ((v.start[neg] >= 0) & (v.start[neg] + l_pos <= batch.lengths)).all()


def test_crop_contents_are_the_source_slices_and_padding_is_zero():
    for _, batch, v in _draws(50):
        for r in range(v.x.shape[0]):
            s, st, ln = int(v.source[r]), int(v.start[r]), int(v.lengths[r])
            torch.testing.assert_close(v.x[r, :ln], batch.x[s, st:st + ln])
            assert (v.x[r, ln:] == 0).all()


def test_same_seed_same_crops():
    a = [(v.start.tolist(), v.lengths.tolist()) for _, _, v in _draws(20, seed=5)]
    b = [(v.start.tolist(), v.lengths.tolist()) for _, _, v in _draws(20, seed=5)]
    c = [(v.start.tolist(), v.lengths.tolist()) for _, _, v in _draws(20, seed=6)]
    assert a == b
    assert a != c


def test_shortest_possible_series_gives_one_step_each():
    v = TSRepSampler(0.3, 0.7)(_batch([2, 50]), torch.Generator().manual_seed(0))
    assert int(v.lengths[2]) == 1 and int(v.lengths[0]) == 1


def test_too_short_or_too_small_batches_are_refused():
    import pytest

    with pytest.raises(ValueError, match="length 1"):
        TSRepSampler(0.3, 0.7)(_batch([1, 50]), torch.Generator())
    with pytest.raises(ValueError, match="at least 2 series"):
        TSRepSampler(0.3, 0.7)(_batch([50]), torch.Generator())


def test_epoch_batches_cover_each_epoch_once_and_resume_exactly():
    from src.data.sampling_order import EpochBatches

    full = EpochBatches(43, 8, drop_last=True, seed=3)
    epochs = []
    for e in range(3):
        full.set_epoch(e)
        epochs.append(list(full))
    for batches in epochs:
        idx = [i for b in batches for _, _, i in b]
        assert len(batches) == 5 and len(set(idx)) == 40  # ragged tail of 3 dropped
    assert epochs[0] != epochs[1]  # reshuffled every epoch
    flat = [b for batches in epochs for b in batches]
    resumed = EpochBatches(43, 8, drop_last=True, seed=3)
    resumed.resume_at(7)  # 7 steps done: epoch 1, batch 2
    replay = list(resumed)
    resumed.set_epoch(2)
    replay += list(resumed)
    assert replay == flat[7:]


def test_epoch_batches_split_ranks_without_overlap():
    from src.data.sampling_order import EpochBatches

    ranks = [list(EpochBatches(40, 4, True, seed=0, rank=r, world_size=2)) for r in (0, 1)]
    assert len(ranks[0]) == len(ranks[1]) == 5
    seen = [i for r in ranks for b in r for _, _, i in b]
    assert sorted(seen) == list(range(40))
