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
from src.losses.ts2vec import (
    hierarchical_contrastive_loss,
)
from src.losses.tstcc import tstcc_loss
from src.losses.vae import reconstruction_error, vae_loss
from src.sampling.crops import TS2VecCropSampler, TSTCCAugmentSampler
from src.sampling.tloss import TLossSampler
from src.sampling.tsrep import TSRepSampler
from tests.conftest import REPO, compose_cfg

BASELINES = ["tloss", "ts2vec", "tstcc", "incr_vae"]


@pytest.fixture(autouse=True)
def _one_thread():
    """These small models run faster on one thread, and the machine is shared."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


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


# TS2Vec ----------------------------------------------------------------------------------------







def _ts2vec_draws(n: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    sampler = TS2VecCropSampler(keep_prob=0.5)
    for _ in range(n):
        b = int(torch.randint(1, 7, (1,), generator=g))
        batch = _batch(_traceable(torch.randint(1, 50, (b,), generator=g).tolist()))
        yield batch, sampler(batch, g)


def test_ts2vec_crops_overlap_within_each_series_and_common_segment_matches():
    overlaps = []
    for batch, v in _ts2vec_draws(300):
        m = int(batch.lengths.min())
        assert min(2, m) <= v.overlap <= m
        overlaps.append(v.overlap / m)
        for i in range(len(batch)):
            t = int(batch.lengths[i])
            s1, l1, s2, l2 = (int(a[i]) for a in (v.start1, v.lengths1, v.start2, v.lengths2))
            assert 0 <= s1 and s1 + l1 <= t and 0 <= s2 and s2 + l2 <= t
            assert s1 <= s2 and s1 + l1 <= s2 + l2  # crop 1 starts first, crop 2 ends last
            assert s1 + l1 - s2 == v.overlap  # they overlap in exactly `overlap` steps
            assert int(v.offset1[i]) == l1 - v.overlap
            torch.testing.assert_close(v.x1[i, :l1], batch.x[i, s1:s1 + l1])
            torch.testing.assert_close(v.x2[i, :l2], batch.x[i, s2:s2 + l2])
        # Through an identity "encoder" the common segments are the same time steps.
        c1, c2 = v.common(v.x1, v.x2)
        assert c1.shape == (len(batch), v.overlap, 2)
        torch.testing.assert_close(c1, c2)
        torch.testing.assert_close(c1[:, 0, 1].long(), v.start2)
        assert 0.2 < v.keep1.float().mean() < 0.8 or v.keep1.numel() < 20
    assert min(overlaps) < 0.3 and max(overlaps) == 1.0


def test_ts2vec_only_the_common_segment_is_contrasted():
    g = torch.Generator().manual_seed(1)
    batch = _batch(_traceable([30, 41, 25, 38]))
    for _ in range(10):
        v = TS2VecCropSampler(0.5)(batch, g)
        z1 = torch.randn(*v.x1.shape[:2], 3, generator=g, requires_grad=True)
        z2 = torch.randn(*v.x2.shape[:2], 3, generator=g, requires_grad=True)
        hierarchical_contrastive_loss(*v.common(z1, z2), alpha=0.5, temporal_unit=0).backward()
        for i in range(4):
            o1 = int(v.offset1[i])
            inside1 = torch.zeros(z1.shape[1], dtype=torch.bool)
            inside1[o1:o1 + v.overlap] = True
            inside2 = torch.zeros(z2.shape[1], dtype=torch.bool)
            inside2[: v.overlap] = True
            assert not z1.grad[i, ~inside1].any() and not z2.grad[i, ~inside2].any()
            assert z1.grad[i, inside1].abs().sum(-1).gt(0).any()


def _small_ts2vec():
    from src.models.ts2vec import TS2VecEncoder

    torch.manual_seed(0)
    return TS2VecEncoder(in_channels=2, hidden_dim=8, depth=3, out_dim=6, kernel_size=3,
                         dropout=0.0)


def test_ts2vec_a_few_optimiser_steps_lower_the_loss():
    enc = _small_ts2vec()
    g = torch.Generator().manual_seed(0)
    batch = _batch([(torch.randn(40, 2, generator=g) * (i + 1)).numpy() for i in range(6)])
    v = TS2VecCropSampler(0.5)(batch, g)

    def loss():
        z1 = enc.per_timestep(v.x1, v.lengths1, v.keep1)
        z2 = enc.per_timestep(v.x2, v.lengths2, v.keep2)
        return hierarchical_contrastive_loss(*v.common(z1, z2), alpha=0.5, temporal_unit=0)

    first, last = _steps_lower(loss, enc.parameters())
    assert last < 0.7 * first


def test_ts2vec_encoder_is_the_running_mean_of_the_weights():
    from src.systems.ts2vec import TS2VecSystem

    net = _small_ts2vec()
    system = TS2VecSystem(net, loss=None, optimizer=None, average_weights=True)
    history = [torch.nn.utils.parameters_to_vector(net.parameters()).detach().clone()]
    for _ in range(3):
        with torch.no_grad():
            for p in net.parameters():
                p.add_(torch.randn_like(p))
        history.append(torch.nn.utils.parameters_to_vector(net.parameters()).detach().clone())
        system.on_train_batch_end(None, None, 0)
    averaged = torch.nn.utils.parameters_to_vector(system.encoder.parameters())
    torch.testing.assert_close(averaged, torch.stack(history).mean(0))
    assert not any(p.requires_grad for p in system.encoder.parameters())


# TS-TCC ----------------------------------------------------------------------------------------



def _ramp_batch(lengths: list[int], channels: int = 3) -> SeriesBatch:
    """Channel c holds (step + 1) * (c + 1): any reordering of steps can be read back."""
    series = [np.arange(1, t + 1, dtype=np.float32)[:, None] * np.arange(1, channels + 1)
              for t in lengths]
    return _batch(series)


def test_tstcc_augmentations_touch_every_channel():
    g = torch.Generator().manual_seed(0)
    batch = _ramp_batch([40, 17, 3, 1, 25])
    sampler = TSTCCAugmentSampler(scale_loc=2.0, scale_sigma=1.1, jitter_sigma=0.0,
                                  max_segments=8)
    n_segments = set()
    for _ in range(100):
        v = sampler(batch, g)
        for i, t in enumerate(batch.lengths.tolist()):
            x, weak, strong = batch.x[i, :t], v.x1[i, :t], v.x2[i, :t]
            # Weak: one scaling factor per channel, constant over time, different per channel.
            factor = weak / x
            torch.testing.assert_close(factor, factor[:1].expand_as(factor))
            assert t == 1 or len(set(factor[0].tolist())) == 3
            # Strong: the same segment permutation of the steps in every channel.
            steps = strong / torch.arange(1, 4)
            torch.testing.assert_close(steps, steps[:, :1].expand_as(steps))
            order = steps[:, 0].round().long() - 1
            assert sorted(order.tolist()) == list(range(t))
            n_segments.add(1 + int((order[1:] != order[:-1] + 1).sum()))
            assert not v.x1[i, t:].any() and not v.x2[i, t:].any()
    assert n_segments == set(range(1, 8))  # 1 .. max_segments - 1 segments
    jittered = TSTCCAugmentSampler(2.0, 1.1, 0.8, 8)(batch, g)
    noise = jittered.x2[0] - torch.sort(jittered.x2[0], dim=0).values  # nonzero in every channel
    assert (noise.abs().sum(0) > 0).all()


def test_tstcc_augmentations_differ_between_batches_in_the_datamodule():
    from src.train import build_datamodule

    dm = build_datamodule(compose_cfg(["model=tstcc", "paths.output_dir=unused"]))
    loader = dm.train_dataloader()
    epochs = []
    for epoch in range(2):
        if hasattr(loader.batch_sampler, "set_epoch"):
            loader.batch_sampler.set_epoch(epoch)  # as Lightning does at each epoch
        seen = {}
        for v in loader:
            assert not torch.allclose(v.x1, v.batch.x) and not torch.allclose(v.x2, v.batch.x)
            for r, i in enumerate(v.batch.index.tolist()):
                seen[i] = (v.batch.x[r], v.x1[r], v.x2[r])
        epochs.append(seen)
    common = set(epochs[0]) & set(epochs[1])
    assert len(common) >= 30
    for i in common:  # the same series, augmented afresh in the next epoch
        (x_a, weak_a, strong_a), (x_b, weak_b, strong_b) = epochs[0][i], epochs[1][i]
        assert torch.equal(x_a, x_b)
        assert not torch.allclose(weak_a, weak_b) and not torch.allclose(strong_a, strong_b)


def _small_tstcc(seed: int = 0):
    from src.models.tstcc import TemporalContrast, TSTCCEncoder
    from src.systems.tstcc import TSTCCSystem

    torch.manual_seed(seed)
    enc = TSTCCEncoder(in_channels=3, out_dim=8, kernel_size=4, stride=1, dropout=0.0,
                       hidden_channels=(4, 6))

    def tc(channels):
        return TemporalContrast(channels, hidden_dim=8, timesteps=3, depth=1, heads=2,
                                mlp_dim=8, dropout=0.0)

    loss = lambda *a: tstcc_loss(*a, temperature=0.2, tc_weight=1.0, cc_weight=0.7)  # noqa: E731
    return TSTCCSystem(enc, loss, torch.optim.Adam, seed=seed, temporal_contrast=tc)


def test_tstcc_context_ends_leave_k_targets_inside_each_series():
    system = _small_tstcc()
    lengths = torch.tensor([3, 10, 7])
    seen = set()
    for _ in range(300):
        t = system.context_ends(lengths, k=2)
        assert (t >= 0).all() and (t + 2 <= lengths - 1).all()
        seen.add(int(t[1]))
    assert seen == set(range(8))
    equal = {int(system.context_ends(torch.tensor([9, 9]), 3)[0]) for _ in range(300)}
    assert equal == set(range(6))  # the reference's randint(T' - k)


def test_tstcc_context_transformer_honours_lengths():
    from src.models.tstcc import SeqTransformer

    torch.manual_seed(0)
    tr = SeqTransformer(channels=5, dim=8, depth=2, heads=2, mlp_dim=8, dropout=0.0).eval()
    seq = torch.randn(3, 9, 5)
    lengths = torch.tensor([9, 4, 1])
    with torch.no_grad():
        batched = tr(seq, lengths)
        alone = torch.cat([tr(seq[i:i + 1, :n], lengths[i:i + 1])
                           for i, n in enumerate(lengths.tolist())])
    torch.testing.assert_close(batched, alone, rtol=1e-5, atol=1e-6)


def test_tstcc_training_mode_statistics_ignore_padding():
    system = _small_tstcc()
    enc = system.encoder.train()
    x, lengths = pad_series([torch.randn(30, 3), torch.randn(11, 3), torch.randn(2, 3)])
    garbage = x.clone()
    garbage[1, 11:], garbage[2, 2:] = 50.0, -7.0
    h, lf = enc.features(x, lengths)
    h_g, _ = enc.features(garbage, lengths)
    for i, n in enumerate(lf.tolist()):
        torch.testing.assert_close(h[i, :, :n], h_g[i, :, :n])
    bn = enc.blocks[0].bn
    assert bn.num_batches_tracked == 2


def test_tstcc_a_few_optimiser_steps_lower_the_loss():
    system = _small_tstcc()
    g = torch.Generator().manual_seed(0)
    batch = _batch([(torch.randn(30, 3, generator=g) * (i + 1)).numpy() for i in range(8)])
    views = TSTCCAugmentSampler(2.0, 1.1, 0.8, 8)(batch, g)

    def loss():
        system.tc_generator.manual_seed(0)  # the same context ends at every evaluation
        return system.compute_loss(views)

    first, last = _steps_lower(loss, system.parameters(), steps=30)
    assert last < 0.8 * first


# Incr-VAE --------------------------------------------------------------------------------------



def _small_vae():
    from src.models.vae import GRUDecoder, GRUVAEEncoder
    from src.systems.vae import VAESystem

    torch.manual_seed(0)
    enc = GRUVAEEncoder(in_channels=2, hidden_size=16, num_layers=1, out_dim=4,
                        bidirectional=True)

    def dec(out_channels, latent_dim):
        return GRUDecoder(out_channels, latent_dim, hidden_size=16, num_layers=1)

    return VAESystem(enc, lambda *a: vae_loss(*a, beta=1.0), torch.optim.Adam, seed=0,
                     decoder=dec)


def _sine_batch() -> SeriesBatch:
    t = [30, 18, 25, 9, 30, 14]
    series = [np.stack([np.sin(np.arange(n) / (2 + i)), np.cos(np.arange(n) / (3 + i))], 1)
              .astype(np.float32) for i, n in enumerate(t)]
    return _batch(series)


def test_vae_a_few_optimiser_steps_lower_the_loss_and_the_reconstruction_improves():
    system = _small_vae()
    batch = _sine_batch()

    def loss():
        x_hat, mean, log_var = system.reconstruct(batch, sample=True)
        return system.loss(batch.x, x_hat, batch.lengths, mean, log_var)

    def scores() -> tuple[float, float]:
        """The loss at fixed reparameterisation noise, the reconstruction error from z = mean."""
        with torch.no_grad():
            system.noise_generator.manual_seed(123)
            fixed = float(loss())
            x_hat, _, _ = system.reconstruct(batch, sample=False)
            return fixed, float(reconstruction_error(batch.x, x_hat, batch.lengths).mean())

    loss_before, recon_before = scores()
    opt = torch.optim.Adam(system.parameters(), lr=1e-2)
    for _ in range(40):  # fresh noise at every step, as in training
        opt.zero_grad()
        loss().backward()
        opt.step()
    loss_after, recon_after = scores()
    assert loss_after < 0.7 * loss_before
    assert recon_after < 0.6 * recon_before


def test_vae_decoder_honours_lengths():
    system = _small_vae().eval()
    batch = _sine_batch()
    with torch.no_grad():
        x_hat, mean, _ = system.reconstruct(batch, sample=False)
        for i, n in enumerate(batch.lengths.tolist()):
            alone = system.decoder(mean[i:i + 1], batch.lengths[i:i + 1], n)
            torch.testing.assert_close(x_hat[i:i + 1, :n], alone, rtol=1e-4, atol=1e-5)
            assert not x_hat[i, n:].any()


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


# CLI runs: each method on each bundled dataset once, one Hydra multirun (one start-up) -----------

DATASETS = ["basicmotions", "japanesevowels"]


@pytest.fixture(scope="module")
def cli_runs(tmp_path_factory):
    sweep = tmp_path_factory.mktemp("baselines")
    cmd = [sys.executable, "-m", "src.train", "-m", f"model={','.join(BASELINES)}",
           f"dataset={','.join(DATASETS)}", "trainer.max_steps=8", "trainer.log_every_n_steps=4",
           "dataset.batch_size=8", "eval.after_train=false", "threads=1", f"hydra.sweep.dir={sweep}",
           "hydra.sweep.subdir=${model.name}-${dataset.name}"]
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900)
    return sweep, res


@pytest.mark.parametrize("model,dataset", [(m, d) for m in BASELINES for d in DATASETS])
def test_cli_run_writes_finite_metrics(cli_runs, model, dataset):
    sweep, res = cli_runs
    assert res.returncode == 0, res.stderr[-3000:]
    run_dir = sweep / f"{model}-{dataset}"
    assert f"run folder: {run_dir}" in res.stdout
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["model"] == model and metrics["dataset"] == dataset
    assert metrics["steps"] == 8
    for key in ("train_time_s", "cluster/nmi", "cluster/silhouette", "cluster/dbi"):
        assert isinstance(metrics[key], float) and math.isfinite(metrics[key]), key

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir / "tb")).Reload()
    assert "train/loss" in events.Tags()["scalars"]
