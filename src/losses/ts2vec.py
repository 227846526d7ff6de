"""TS2Vec's hierarchical contrastive loss (Yue et al. 2022), a pure function of the per-step
representations of the common segment of two views. Plain dot products, no temperature."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def _contrast(z: Tensor, n: int) -> Tensor:
    """Mean -log softmax of the positive pairs (r, r + n) and (r + n, r), r < n, each row's
    softmax over the 2n - 1 other rows. z (G, 2n, D): G independent groups."""
    sim = z @ z.transpose(1, 2)  # (G, 2n, 2n)
    off_diag = ~torch.eye(2 * n, dtype=torch.bool, device=z.device)
    logits = sim.masked_select(off_diag).reshape(z.shape[0], 2 * n, 2 * n - 1)
    nll = -F.log_softmax(logits, dim=-1)
    r = torch.arange(n, device=z.device)
    # Without the diagonal, column c < row holds c and column c >= row holds c + 1.
    return (nll[:, r, n + r - 1].mean() + nll[:, n + r, r].mean()) / 2


def instance_contrastive_loss(z1: Tensor, z2: Tensor) -> Tensor:
    """At each step, each series' two views against the other 2B - 2 rows: z (B, T, D) -> ()."""
    b = z1.shape[0]
    if b == 1:
        return z1.new_zeros(())
    return _contrast(torch.cat([z1, z2], dim=0).transpose(0, 1), b)


def temporal_contrastive_loss(z1: Tensor, z2: Tensor) -> Tensor:
    """For each series, each step's two views against the other 2T - 2 steps: (B, T, D) -> ()."""
    t = z1.shape[1]
    if t == 1:
        return z1.new_zeros(())
    return _contrast(torch.cat([z1, z2], dim=1), t)


def hierarchical_contrastive_loss(z1: Tensor, z2: Tensor, alpha: float, temporal_unit: int
                                  ) -> Tensor:
    """Mean over scales of alpha * instance + (1 - alpha) * temporal contrast (the latter from
    scale `temporal_unit` on), max-pooling time by 2 between scales until one step is left.

    z1, z2 (B, T, D): the two views' representations of the same T steps.
    """
    loss = z1.new_zeros(())
    scales = 0
    while z1.shape[1] > 1:
        if alpha != 0:
            loss = loss + alpha * instance_contrastive_loss(z1, z2)
        if scales >= temporal_unit and alpha != 1:
            loss = loss + (1 - alpha) * temporal_contrastive_loss(z1, z2)
        scales += 1
        z1 = F.max_pool1d(z1.transpose(1, 2), kernel_size=2).transpose(1, 2)
        z2 = F.max_pool1d(z2.transpose(1, 2), kernel_size=2).transpose(1, 2)
    if z1.shape[1] == 1:
        if alpha != 0:
            loss = loss + alpha * instance_contrastive_loss(z1, z2)
        scales += 1
    return loss / scales
