"""Encode a padded batch of very different lengths in a few length buckets.

Exact: each row's representation depends only on its own valid steps (causal convolutions,
length-aware pooling), so cutting the batch into groups of similar length and trimming each
group's padding changes no value; it only skips the padded steps, and lets the 1x1 collapse
of the encoder apply to more layers in the short groups.
"""

from __future__ import annotations

from itertools import pairwise

import torch
from torch import Tensor, nn

# Cost of one extra encoder call, in padded row-steps: a rough CPU figure that stops
# bucketing from splitting small batches for no gain.
CALL_COST = 2048


def plan_buckets(lengths: Tensor, max_buckets: int) -> list[Tensor]:
    """Row indices of each bucket: rows sorted by length, split into k equal-count groups,
    with k <= max_buckets chosen to minimise padded row-steps + k * CALL_COST."""
    order = torch.argsort(lengths)
    sorted_len = lengths[order]
    n = len(order)
    best, best_cost = [order], float(n * int(sorted_len[-1])) + CALL_COST
    for k in range(2, min(max_buckets, n) + 1):
        bounds = [round(i * n / k) for i in range(k + 1)]
        cost = sum((hi - lo) * int(sorted_len[hi - 1]) for lo, hi in pairwise(bounds))
        cost += k * CALL_COST
        if cost < best_cost:
            best_cost = cost
            best = [order[lo:hi] for lo, hi in pairwise(bounds)]
    return best


def encode_bucketed(encoder: nn.Module, x: Tensor, lengths: Tensor, max_buckets: int) -> Tensor:
    """encoder(x, lengths) computed bucket by bucket: x (V, T, C), lengths (V,) -> (V, L)."""
    if max_buckets <= 1:
        return encoder(x, lengths)
    buckets = plan_buckets(lengths, max_buckets)
    if len(buckets) == 1:
        return encoder(x[:, : int(lengths.max())], lengths)
    parts = [encoder(x[rows, : int(lengths[rows].max())], lengths[rows]) for rows in buckets]
    out = torch.empty(x.shape[0], parts[0].shape[1], dtype=parts[0].dtype, device=x.device)
    return out.index_put((torch.cat(buckets),), torch.cat(parts))
