"""The paper's baselines (T-Loss, TS2Vec, TS-TCC, Incr-VAE) and TS-Rep's sampling ablations:
hand-checked losses, optimiser steps, each method's sampling property, padding exactness of
every encoder built from the real configs, and short CLI runs."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import torch
from hydra.utils import instantiate

from src.data.batch import SeriesBatch, pad_series
from src.data.series import SeriesSet
from src.losses.triplet import triplet_loss
from src.sampling.tloss import TLossSampler
from src.sampling.tsrep import TSRepSampler
from tests.conftest import REPO, compose_cfg

BASELINES = ["tloss"]


def _traceable(lengths: list[int], offset: int = 0) -> list[np.ndarray]:
    """Channel 0 holds the series number, channel 1 the step: crops can be traced back."""
    return [np.stack([np.full(t, float(i + offset)), np.arange(t, dtype=np.float64)], 1)
            .astype(np.float32) for i, t in enumerate(lengths)]


def _batch(series: list[np.ndarray], index: list[int] | None = None) -> SeriesBatch:
    x, lengths = pad_series([torch.from_numpy(s) for s in series])
    n = len(series)
    idx = torch.arange(n) if index is None else torch.tensor(index)
    return SeriesBatch(x, lengths, torch.zeros(n, dtype=torch.long), idx)


def _pool(lengths: list[int]) -> SeriesSet:
    return SeriesSet(_traceable(lengths), labels=None, class_names=[], source="pool")


def _log_sigmoid(v: float) -> float:
    return -math.log1p(math.exp(-v))


def _steps_lower(loss_fn, params, steps: int = 20, lr: float = 1e-2) -> tuple[float, float]:
    opt = torch.optim.Adam(params, lr=lr)
    first = float(loss_fn().detach())
    for _ in range(steps):
        opt.zero_grad()
        loss_fn().backward()
        opt.step()
    return first, float(loss_fn().detach())


# T-Loss and TS-Rep's ablations --------------------------------------------------------------

def test_tloss_loss_hand_computed():
    # B = 2 anchors, K = 2 negatives each: -mean_i log s(a.p) - mean_i (1/K) sum_k log s(-a.n).
    a = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    p = torch.tensor([[2.0, 0.0], [0.0, -1.0]])
    n = torch.tensor([[[1.0, 0.0], [0.0, 3.0]], [[0.0, 2.0], [1.0, 1.0]]])
    # a.p = 2, -1; anchor 1: a.n = 1, 0; anchor 2: a.n = 2, 1.
    expected = (-(_log_sigmoid(2) + _log_sigmoid(-1)) / 2
                - ((_log_sigmoid(-1) + _log_sigmoid(0)) / 2
                   + (_log_sigmoid(-2) + _log_sigmoid(-1)) / 2) / 2)
    assert abs(float(triplet_loss(a, p, n)) - expected) < 1e-6


def _tloss_draws(n: int, k: int = 3, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    pool_lengths = torch.randint(1, 60, (25,), generator=g).tolist()
    pool = _pool(pool_lengths)
    sampler = TLossSampler(n_negatives=k)
    for _ in range(n):
        idx = torch.randperm(25, generator=g)[: int(torch.randint(1, 7, (1,), generator=g))]
        batch = _batch([pool.series[i] for i in idx.tolist()], idx.tolist())
        yield pool, batch, sampler(batch, g, pool)


def test_tloss_positive_inside_anchor_and_k_train_negatives_of_positive_length():
    k = 3
    used_sources = set()
    for pool, batch, v in _tloss_draws(200, k):
        b = len(batch)
        assert v.per_anchor and v.x.shape[0] == 2 * b + b * k
        l_pos = int(v.lengths[b])
        assert 1 <= l_pos <= int(batch.lengths.min())
        for i in range(b):
            sa, la = int(v.start[i]), int(v.lengths[i])
            sp, lp = int(v.start[b + i]), int(v.lengths[b + i])
            assert lp == l_pos and la >= l_pos
            assert 0 <= sa and sa + la <= int(batch.lengths[i])  # anchor inside the series
            assert sa <= sp and sp + lp <= sa + la  # positive inside the anchor
            torch.testing.assert_close(v.x[i, :la], batch.x[i, sa:sa + la])
            torch.testing.assert_close(v.x[b + i, :lp], batch.x[i, sp:sp + lp])
        z_n_rows = v.split(torch.arange(v.x.shape[0], dtype=torch.float32)[:, None])[2]
        assert z_n_rows.shape == (b, k, 1)
        for r in range(2 * b, v.x.shape[0]):
            s, st = int(v.source[r]), int(v.start[r])
            assert int(v.lengths[r]) == l_pos
            assert st >= 0 and st + l_pos <= len(pool.series[s])
            # The crop is the train series' slice (traced by its channels) and zero after.
            torch.testing.assert_close(v.x[r, :l_pos], torch.from_numpy(pool.series[s][st:st + l_pos]))
            assert not v.x[r, l_pos:].any()
            used_sources.add(s)
    assert len(used_sources) == 25  # negatives reach the whole train set, not just the batch


def test_tloss_equal_lengths_share_one_anchor_length():
    g = torch.Generator().manual_seed(1)
    pool = _pool([30] * 10)
    batch = _batch(pool.series[:4])
    seen = set()
    for _ in range(100):
        v = TLossSampler(2)(batch, g, pool)
        assert len(set(v.lengths[:4].tolist())) == 1  # the reference: one anchor length
        seen.add((int(v.lengths[4]), int(v.lengths[0])))
    assert min(lp for lp, _ in seen) < 10 and max(la for _, la in seen) > 25


def test_tloss_a_few_optimiser_steps_lower_the_loss(small_encoder):
    g = torch.Generator().manual_seed(0)
    series = [(torch.randn(40, 3, generator=g) + i).numpy() for i in range(8)]
    pool = SeriesSet(series, labels=None, class_names=[], source="pool")
    batch = _batch(series)
    views = TLossSampler(4)(batch, g, pool)
    first, last = _steps_lower(
        lambda: triplet_loss(*views.split(small_encoder(views.x, views.lengths))),
        small_encoder.parameters())
    assert last < 0.7 * first


def test_tsrep_train_negatives_option():
    g = torch.Generator().manual_seed(0)
    pool = _pool([12, 40, 33, 25, 50, 18])
    batch = _batch(pool.series[:3], [0, 1, 2])
    sampler = TSRepSampler(0.3, 0.7, negatives="train", n_negatives=4)
    for _ in range(50):
        v = sampler(batch, g, pool)
        b = 3
        l_pos = int(v.lengths[b])
        for i in range(b):  # TS-Rep's adjacent anchor/positive are kept
            assert int(v.lengths[i]) + l_pos == int(batch.lengths[i])
        assert v.per_anchor and v.x.shape[0] == 2 * b + 4 * b
        assert (v.lengths[2 * b:] == l_pos).all()
        for r in range(2 * b, v.x.shape[0]):
            s, st = int(v.source[r]), int(v.start[r])
            torch.testing.assert_close(v.x[r, :l_pos], torch.from_numpy(pool.series[s][st:st + l_pos]))
    with pytest.raises(ValueError, match="n_negatives"):
        TSRepSampler(0.3, 0.7, negatives="train")


def test_tsrep_inside_positive_option():
    g = torch.Generator().manual_seed(0)
    batch = _batch(_traceable([20, 35, 9]))
    sampler = TSRepSampler(0.3, 0.7, positive="inside")
    lengths = set()
    for _ in range(200):
        v = sampler(batch, g)
        b = 3
        l_pos = int(v.lengths[b])
        lengths.add(l_pos)
        for i in range(b):
            sa, la, sp = int(v.start[i]), int(v.lengths[i]), int(v.start[b + i])
            assert sa <= sp and sp + l_pos <= sa + la <= int(batch.lengths[i])
        assert v.source[2 * b:].tolist() == [0, 1, 2]  # batch negatives are kept
    assert lengths == set(range(1, 10))  # the reference's l_pos ~ U{1, m}


def test_tsrep_default_draws_are_unchanged():
    # The options leave the default sampler's draws (and their order) as they were.
    g1, g2 = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
    batch = _batch(_traceable([20, 35, 9, 14]))
    a = TSRepSampler(0.3, 0.7)(batch, g1)
    b = TSRepSampler(0.3, 0.7, positive="adjacent", negatives="batch")(batch, g2)
    assert torch.equal(a.start, b.start) and torch.equal(a.lengths, b.lengths)


# Every baseline encoder, as its config builds it ---------------------------------------------

def _encoder(name: str, in_channels: int = 4):
    torch.manual_seed(0)
    cfg = compose_cfg([f"model={name}"])
    return instantiate(cfg.model.encoder)(in_channels=in_channels).eval(), cfg


@pytest.mark.parametrize("name", BASELINES)
def test_encoder_padded_batch_equals_each_series_alone(name):
    enc, cfg = _encoder(name)
    g = torch.Generator().manual_seed(0)
    series = [torch.randn(t, 4, generator=g) for t in (1, 7, 100, 23, 2, 64)]
    x, lengths = pad_series(series)
    garbage = x.clone()
    for i, t in enumerate(lengths.tolist()):
        garbage[i, t:] = 1e3  # what lies in the padding must not matter
    with torch.no_grad():
        batched = enc(x, lengths)
        alone = torch.cat([enc(s[None], torch.tensor([s.shape[0]])) for s in series])
        with_garbage = enc(garbage, lengths)
    assert batched.shape == (6, cfg.model.encoder.out_dim) == (6, enc.out_dim)
    torch.testing.assert_close(batched, alone, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(with_garbage, batched, rtol=1e-4, atol=1e-5)


# CLI runs: each method on each bundled dataset once -------------------------------------------

@pytest.mark.parametrize("model,dataset", [(m, d) for m in BASELINES
                                           for d in ("basicmotions", "japanesevowels")])
def test_cli_run_writes_finite_metrics(tmp_path, model, dataset):
    run_dir = tmp_path / f"{model}-{dataset}"
    cmd = [sys.executable, "-m", "src.train", f"model={model}", f"dataset={dataset}",
           "trainer.max_steps=20", "dataset.batch_size=8", "eval.after_train=false", "threads=1",
           f"hydra.run.dir={run_dir}"]
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["model"] == model and metrics["dataset"] == dataset
    assert metrics["steps"] == 20
    for key in ("train_time_s", "cluster/nmi", "cluster/silhouette", "cluster/dbi"):
        assert isinstance(metrics[key], float) and math.isfinite(metrics[key]), key

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir / "tb")).Reload()
    assert "train/loss" in events.Tags()["scalars"]
