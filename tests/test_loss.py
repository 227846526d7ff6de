"""Triplet loss (paper Eq. 1 with the reference's 1/(B-1)) on hand-computed cases."""

from __future__ import annotations

import math

import torch

from src.losses.triplet import triplet_loss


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
