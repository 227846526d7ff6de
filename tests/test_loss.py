"""Every loss of src/losses on hand-computed cases: the triplet loss of TS-Rep and T-Loss (paper
Eq. 1 with the reference's 1/(B-1)), TS2Vec's contrasts, TS-TCC's and the VAE's."""

from __future__ import annotations

import math

import torch

from src.losses.triplet import triplet_loss
from src.losses.ts2vec import (
    hierarchical_contrastive_loss,
    instance_contrastive_loss,
    temporal_contrastive_loss,
)
from src.losses.tstcc import nt_xent_loss, temporal_contrast_loss, tstcc_loss
from src.losses.vae import kl_divergence, reconstruction_error, vae_loss


def _log_sigmoid(v: float) -> float:
    return -math.log1p(math.exp(-v))


def test_batch_negatives_hand_computed():
    a = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    p = torch.tensor([[1.0, 0.0], [0.0, 2.0]])
    n = torch.tensor([[1.0, 1.0], [2.0, 0.0]])
    # a1.p1 = 1, a2.p2 = 2; anchor 1 uses n2: a1.n2 = 2; anchor 2 uses n1: a2.n1 = 1.
    expected = -(_log_sigmoid(1) + _log_sigmoid(2)) / 2 - (_log_sigmoid(-2) + _log_sigmoid(-1)) / 2
    assert abs(expected - 1.9401897) < 1e-6
    assert abs(float(triplet_loss(a, p, n)) - expected) < 1e-6


def test_batch_negatives_average_over_b_minus_one():
    g = torch.Generator().manual_seed(0)
    a, p, n = (torch.randn(5, 3, generator=g) for _ in range(3))
    total = 0.0
    for i in range(5):
        total -= _log_sigmoid(float(a[i] @ p[i]))
        total -= sum(_log_sigmoid(-float(a[i] @ n[j])) for j in range(5) if j != i) / 4
    assert abs(float(triplet_loss(a, p, n)) - total / 5) < 1e-5


def test_per_anchor_negatives_hand_computed():
    a = torch.tensor([[1.0, 0.0]])
    p = torch.tensor([[0.5, 0.0]])
    n = torch.tensor([[[1.0, 0.0], [-1.0, 0.0]]])  # (B=1, K=2, L=2)
    expected = -_log_sigmoid(0.5) - (_log_sigmoid(-1) + _log_sigmoid(1)) / 2
    assert abs(float(triplet_loss(a, p, n)) - expected) < 1e-6


def test_large_logits_stay_finite():
    a = torch.tensor([[100.0], [-100.0]])
    loss = triplet_loss(a, -a, a)
    assert torch.isfinite(loss) and float(loss) > 1000


def test_a_few_optimiser_steps_lower_the_loss(small_encoder):
    from src.data.batch import SeriesBatch, pad_series
    from src.sampling.tsrep import TSRepSampler

    g = torch.Generator().manual_seed(0)
    series = [torch.randn(40, 3, generator=g) + i for i in range(8)]
    x, lengths = pad_series(series)
    batch = SeriesBatch(x, lengths, torch.zeros(8, dtype=torch.long), torch.arange(8))
    views = TSRepSampler(0.3, 0.7)(batch, g)
    opt = torch.optim.Adam(small_encoder.parameters(), lr=1e-2)

    def loss() -> torch.Tensor:
        return triplet_loss(*views.split(small_encoder(views.x, views.lengths)))

    first = float(loss().detach())
    for _ in range(20):
        opt.zero_grad()
        loss().backward()
        opt.step()
    assert float(loss().detach()) < 0.7 * first


def test_gathered_negatives_exclude_only_the_own_row():
    g = torch.Generator().manual_seed(1)
    a, p = torch.randn(3, 4, generator=g), torch.randn(3, 4, generator=g)
    n = torch.randn(6, 4, generator=g)  # two ranks' negatives; this rank's are rows 3..5
    own = torch.tensor([3, 4, 5])
    total = 0.0
    for i in range(3):
        total -= _log_sigmoid(float(a[i] @ p[i]))
        total -= sum(_log_sigmoid(-float(a[i] @ n[j])) for j in range(6) if j != 3 + i) / 5
    assert abs(float(triplet_loss(a, p, n, own=own)) - total / 3) < 1e-5
    # own defaults to the diagonal
    torch.testing.assert_close(triplet_loss(a, p, n[:3]), triplet_loss(a, p, n[:3], own=torch.arange(3)))


# The baselines' losses (T-Loss, TS2Vec, TS-TCC, Incr-VAE), hand-computed


def _nll(logits: list[float], pos: int) -> float:
    return -logits[pos] + math.log(sum(math.exp(v) for v in logits))


# Four rows r = (view 1 of series 0, of series 1, view 2 of series 0, of series 1), D = 1: each
# row's positive is its other view, the softmax runs over the 3 other rows, logits r_i r_j.
_R = [1.0, 0.0, 2.0, -1.0]
_R_EXPECTED = (_nll([0.0, 2.0, -1.0], 1) + _nll([0.0, 0.0, 0.0], 2)
               + _nll([2.0, 0.0, -2.0], 0) + _nll([-1.0, 0.0, -2.0], 1)) / 4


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


def test_ts2vec_instance_and_temporal_contrast_hand_computed():
    # Instance: B = 2 series, T = 1 step. Temporal: B = 1 series, T = 2 steps. Same rows.
    z1, z2 = torch.tensor([[[1.0]], [[0.0]]]), torch.tensor([[[2.0]], [[-1.0]]])
    assert abs(float(instance_contrastive_loss(z1, z2)) - _R_EXPECTED) < 1e-6
    z1, z2 = torch.tensor([[[1.0], [0.0]]]), torch.tensor([[[2.0], [-1.0]]])
    assert abs(float(temporal_contrastive_loss(z1, z2)) - _R_EXPECTED) < 1e-6
    assert float(instance_contrastive_loss(z1, z2)) == 0.0  # one series: no instance term


def test_ts2vec_hierarchical_loss_averages_the_scales():
    g = torch.Generator().manual_seed(0)
    z1, z2 = torch.randn(3, 5, 4, generator=g), torch.randn(3, 5, 4, generator=g)
    pool = [(z1, z2)]
    for _ in range(2):  # T = 5 -> 2 -> 1 (max pool by 2, the odd step dropped)
        a, b = pool[-1]
        pool.append(tuple(torch.nn.functional.max_pool1d(v.transpose(1, 2), 2).transpose(1, 2)
                          for v in (a, b)))
    expected = sum(0.5 * instance_contrastive_loss(a, b) + 0.5 * temporal_contrastive_loss(a, b)
                   for a, b in pool[:2]) + 0.5 * instance_contrastive_loss(*pool[2])
    got = hierarchical_contrastive_loss(z1, z2, alpha=0.5, temporal_unit=0)
    torch.testing.assert_close(got, expected / 3)


def test_tstcc_losses_hand_computed():
    # Temporal contrast, K = 1, B = 2, C = 1: logits [i, j] = z_i p_j, positive j = i.
    preds, targets = torch.tensor([[[1.0], [2.0]]]), torch.tensor([[[1.0], [-1.0]]])
    expected_tc = (_nll([1.0, 2.0], 0) + _nll([-1.0, -2.0], 1)) / 2
    assert abs(float(temporal_contrast_loss(preds, targets)) - expected_tc) < 1e-6
    # NT-Xent, B = 2: rows a, b (view 1), c, d (view 2); cosine similarities / tau.
    z1, z2 = torch.tensor([[1.0, 0.0], [0.0, 1.0]]), torch.tensor([[1.0, 1.0], [0.0, 1.0]])
    tau, r = 0.5, 1 / math.sqrt(2)
    # a: (b 0, c r, d 0) pos c; b: (a 0, c r, d 1) pos d; c: (a r, b r, d r) pos a;
    # d: (a 0, b 1, c r) pos b.
    expected_cc = (_nll([0, r / tau, 0], 1) + _nll([0, r / tau, 1 / tau], 2)
                   + _nll([r / tau] * 3, 0) + _nll([0, 1 / tau, r / tau], 1)) / 4
    assert abs(float(nt_xent_loss(z1, z2, tau)) - expected_cc) < 1e-5
    total = tstcc_loss(preds, targets, preds, targets, z1, z2, temperature=tau, tc_weight=1.0,
                       cc_weight=0.7)
    assert abs(float(total) - (2 * expected_tc + 0.7 * expected_cc)) < 1e-5


def test_vae_loss_hand_computed():
    x = torch.tensor([[[1.0, 2.0], [3.0, 4.0]], [[1.0, -1.0], [9.0, 9.0]]])  # series 2: 1 step
    x_hat = torch.tensor([[[0.0, 2.0], [3.0, 2.0]], [[0.0, 0.0], [0.0, 0.0]]])
    lengths = torch.tensor([2, 1])
    # 0.5 * squared errors over valid steps: series 1: (1 + 0 + 0 + 4) / 2, series 2: (1 + 1) / 2
    torch.testing.assert_close(reconstruction_error(x, x_hat, lengths), torch.tensor([2.5, 1.0]))
    mean, log_var = torch.tensor([[1.0, 0.0], [0.0, 0.0]]), torch.tensor([[0.0, math.log(2.0)],
                                                                           [0.0, 0.0]])
    # 0.5 * (m^2 + s^2 - 1 - log s^2): series 1: 0.5 * (1 + (2 - 1 - log 2)), series 2: 0
    kl = torch.tensor([0.5 * (2 - math.log(2.0)), 0.0])
    torch.testing.assert_close(kl_divergence(mean, log_var), kl)
    expected = ((2.5 + 0.5 * float(kl[0])) + 1.0) / 2
    assert abs(float(vae_loss(x, x_hat, lengths, mean, log_var, beta=0.5)) - expected) < 1e-6
