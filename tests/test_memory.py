"""Bounded memory on long series (issue 31): encoding batches, view-length bounds, the
crop copy, and src.systems.memory_budget's estimate and refusal."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from src.data.batch import SeriesBatch, pad_series
from src.data.series import SeriesSet
from src.models.encoder import CausalCNNEncoder
from src.models.represent import length_batches
from src.run.config_checks import ConfigError


def _set(lengths: list[int], c: int = 2) -> SeriesSet:
    rng = np.random.default_rng(0)
    return SeriesSet([rng.normal(size=(t, c)).astype(np.float32) for t in lengths], None, [],
                     "mem.npz")


def _batch(lengths: list[int], c: int = 2) -> SeriesBatch:
    g = torch.Generator().manual_seed(0)
    x, lens = pad_series([torch.randn(t, c, generator=g) for t in lengths])
    return SeriesBatch(x=x, lengths=lens, labels=torch.full((len(lengths),), -1),
                       index=torch.arange(len(lengths)))


def test_length_batches_bound_count_and_row_steps_and_cover_every_series_once():
    lengths = np.array([5, 300, 7, 10_000, 40, 40, 2, 900, 50_000, 3])
    batches = length_batches(lengths, batch_size=3, row_steps=1000)
    flat = np.concatenate(batches)
    assert sorted(flat.tolist()) == list(range(len(lengths)))
    assert np.all(np.diff(lengths[flat]) >= 0)  # shortest first
    for b in batches:
        assert len(b) <= 3
        assert len(b) == 1 or len(b) * lengths[b].max() <= 1000
    assert [len(b) for b in batches if lengths[b].max() > 1000] == [1, 1]  # alone


def _samplers():
    from src.sampling.crops import TS2VecCropSampler, TSTCCAugmentSampler
    from src.sampling.tloss import TLossSampler
    from src.sampling.tsrep import TSRepSampler

    return [TSRepSampler(0.3, 0.7), TSRepSampler(0.3, 0.7, positive="inside"),
            TSRepSampler(0.3, 0.7, negatives="train", n_negatives=3), TLossSampler(4),
            TS2VecCropSampler(0.5), TSTCCAugmentSampler(1.0, 0.1, 0.1, 5)]


@pytest.mark.parametrize("i", range(6))
def test_view_length_bounds_bound_every_drawn_view(i):
    """Row for row, no view a sampler draws is longer than its view_length_bounds."""
    sampler = _samplers()[i]
    lengths = [400, 37, 120, 9]
    pool = _set(lengths)
    bounds = sampler.view_length_bounds(torch.tensor(lengths))
    for seed in range(30):
        views = sampler(_batch(lengths), torch.Generator().manual_seed(seed), pool)
        drawn = (torch.cat([views.lengths1, views.lengths2]) if hasattr(views, "lengths1")
                 else torch.cat([views.lengths, views.lengths]) if hasattr(views, "x2")
                 else views.lengths)
        assert drawn.shape == bounds.shape
        assert bool((drawn <= bounds).all()), (drawn, bounds)


def test_gather_crops_copy_path_equals_the_one_gather_path(monkeypatch):
    from src.sampling import views

    x = torch.randn(3, 500, 2)
    source, start, length = torch.tensor([0, 2, 1, 0]), torch.tensor([0, 10, 499, 3]), \
        torch.tensor([500, 90, 1, 7])
    one = views.gather_crops(x, source, start, length)
    monkeypatch.setattr(views, "GATHER_ROW_STEPS", 0)
    torch.testing.assert_close(views.gather_crops(x, source, start, length), one,
                               rtol=0, atol=0)


def _paper() -> CausalCNNEncoder:
    torch.manual_seed(0)
    return CausalCNNEncoder(6, 40, 10, 80, 100, 3, 0.01)


def test_bytes_per_row_step_of_the_paper_encoder_and_no_side_effects():
    from src.systems.memory_budget import bytes_per_row_step

    enc = _paper().eval()
    state = {k: v.clone() for k, v in enc.state_dict().items()}
    rng = torch.get_rng_state()
    b = bytes_per_row_step(enc, 6)
    # 40 channels x 4 bytes x ~4 saved tensors per convolution pair, 11 blocks (the last 80 wide)
    assert 4 * 1024 < b < 9 * 1024, b
    assert not enc.training and enc.chunk_steps is not None
    assert torch.equal(torch.get_rng_state(), rng)
    assert all(torch.equal(v, state[k]) for k, v in enc.state_dict().items())


def test_estimate_follows_chunks_not_the_series_and_refuses_over_budget(monkeypatch):
    from src.sampling.tsrep import TSRepSampler
    from src.systems import memory_budget as mb

    train = _set([200_000, 1000, 1000, 1000, 1000, 1000], c=6)
    enc, sampler = _paper(), TSRepSampler(0.3, 0.7)
    chunked = mb.estimate_training(train, 6, sampler, enc, 4)
    enc.chunk_steps = None
    one_pass = mb.estimate_training(train, 6, sampler, enc, 4)
    assert chunked.row_steps <= 4 * 65536 < one_pass.row_steps
    assert one_pass.activations > 5 * chunked.activations
    # the data terms: the padded batch (6 x 200,000 x 6 floats) and 18 views of <= 200,000
    assert chunked.batch == 6 * 200_000 * 6 * 4 and chunked.views <= 18 * 200_000 * 6 * 4
    monkeypatch.setenv(mb.BUDGET_ENV, f"{(chunked.total + 1) / mb.GIB}")
    mb.check_training_memory(train, 6, sampler, enc.__class__(6, 40, 10, 80, 100, 3, 0.01), 4)
    with pytest.raises(ConfigError, match=r"series 0 of 200,000 steps.*set "
                                          r"model.encoder.chunk_steps=65536"):
        mb.check_training_memory(train, 6, sampler, enc, 4)
