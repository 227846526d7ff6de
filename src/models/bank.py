"""Nearest-neighbour bank S of train-set representations (TS-Rep's NN positive)."""

from __future__ import annotations

import torch
from torch import Tensor, nn


class NNBank(nn.Module):
    """An (N, L) table of train-set representations, searched exactly under L1 in chunks.

    Buffers (saved in checkpoints): values (N, L), filled (N,) bool. Memory for a search is
    bounded by queries x chunk_size distances, whatever N is.
    """

    def __init__(self, size: int, dim: int, chunk_size: int):
        super().__init__()
        self.register_buffer("values", torch.zeros(size, dim))
        self.register_buffer("filled", torch.zeros(size, dtype=torch.bool))
        self.chunk_size = chunk_size

    @torch.no_grad()
    def update(self, index: Tensor, z: Tensor) -> None:
        """Store detached rows z (B, L) at train indices index (B,)."""
        self.values[index] = z.detach().to(self.values.dtype)
        self.filled[index] = True

    @torch.no_grad()
    def replace_all(self, z: Tensor) -> None:
        """Replace the whole table with z (N, L) (epoch-end refresh)."""
        self.values.copy_(z.detach())
        self.filled.fill_(True)

    @torch.no_grad()
    def nearest(self, queries: Tensor, exclude: Tensor) -> Tensor:
        """Index of each query's L1 nearest filled row, skipping the rows in `exclude`.

        queries (Q, L), exclude (E,) train indices -> (Q,) int64, -1 where no row qualifies.
        """
        allowed = self.filled.clone()
        allowed[exclude] = False
        best = torch.full((queries.shape[0],), float("inf"), device=queries.device)
        best_idx = torch.full((queries.shape[0],), -1, dtype=torch.long, device=queries.device)
        q = queries.detach().to(self.values.dtype)
        for lo in range(0, self.values.shape[0], self.chunk_size):
            hi = min(lo + self.chunk_size, self.values.shape[0])
            ok = allowed[lo:hi]
            if not ok.any():
                continue
            d = torch.cdist(q, self.values[lo:hi], p=1.0)  # (Q, n)
            d.masked_fill_(~ok[None, :], float("inf"))
            dmin, arg = d.min(dim=1)
            better = dmin < best
            best = torch.where(better, dmin, best)
            best_idx = torch.where(better, arg + lo, best_idx)
        return best_idx
