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
# bucketing from splitting small batches for no gain. 1024 was measured against 2048 on the
# four src.benchmarks.step shapes (docs/performance.md, 2026-12-17): JapaneseVowels steps 10 % faster,
# the others within noise.
CALL_COST = 1024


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


def encode_bucketed(encoder: nn.Module, x: Tensor, lengths: Tensor, max_buckets: int,
                    host_lengths: Tensor | None = None) -> Tensor:
    """encoder(x, lengths) computed bucket by bucket: x (V, T, C), lengths (V,) -> (V, L).

    host_lengths: a CPU copy of lengths for planning the buckets (on a GPU, planning on
    `lengths` itself would read them back to the host at every step)."""
    if max_buckets <= 1:
        return encoder(x, lengths)
    plan = lengths if host_lengths is None else host_lengths
    buckets = plan_buckets(plan, max_buckets)
    if len(buckets) == 1:
        return encoder(x[:, : int(plan.max())], lengths)
    tops = [int(plan[rows].max()) for rows in buckets]
    rows = [r.to(x.device, non_blocking=True) for r in buckets]
    parts = [encoder(x[r, :top], lengths[r]) for r, top in zip(rows, tops, strict=True)]
    out = torch.empty(x.shape[0], parts[0].shape[1], dtype=parts[0].dtype, device=x.device)
    return out.index_put((torch.cat(rows),), torch.cat(parts))
