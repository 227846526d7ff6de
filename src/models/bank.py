"""Nearest-neighbour bank S of train-set representations (TS-Rep's NN positive).

Two exact L1 searches (`search`): "torch", torch.cdist over blocks of `chunk_size` rows
(any device); "faiss", faiss's brute-force L1 k-NN (`faiss.knn`, CPU, bounded memory),
2-3x faster on CPU. Both return the nearest allowed row; only exact distance ties may be
broken differently. The faiss path is taken for a CPU float32 bank whose rows are all filled
(epoch mode always, online mode once every row was written); otherwise torch's.
"""

from __future__ import annotations

import logging

import torch
from torch import Tensor, nn

from src.machine import hardware

# How the NN bank is filled (model.bank.mode; docs/fidelity.md): the train set re-encoded at
# each epoch end, positive crops written batch by batch (the reference), or the crops of the
# previous epoch.
BANK_MODES = ("epoch", "online", "previous_epoch")

SEARCHES = ("torch", "faiss")

# faiss's loader logs each SIMD build it could not load (ModuleNotFoundError lines at INFO,
# which Hydra's job logging prints in every run): only its warnings are worth showing.
logging.getLogger("faiss.loader").setLevel(logging.WARNING)


def _faiss():
    try:
        import faiss
    except ImportError as err:  # pragma: no cover - faiss-cpu is a dependency
        raise ImportError("model.bank.search=faiss needs faiss-cpu (pip install faiss-cpu); "
                          "or use model.bank.search=torch") from err
    return faiss


class NNBank(nn.Module):
    """An (N, L) table of train-set representations, searched exactly under L1 in chunks.

    Buffers (saved in checkpoints): values (N, L), filled (N,) bool. Memory for a search is
    bounded by queries x chunk_size distances, whatever N is.
    """

    def __init__(self, size: int, dim: int, chunk_size: int, search: str):
        super().__init__()
        if search not in SEARCHES:
            raise ValueError(f"model.bank.search must be one of {SEARCHES}; got {search!r}")
        if search == "faiss":
            _faiss()
        self.register_buffer("values", torch.zeros(size, dim))
        self.register_buffer("filled", torch.zeros(size, dtype=torch.bool))
        self.chunk_size = chunk_size
        self.search = search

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
        if (self.search == "faiss" and self.values.device.type == "cpu"
                and self.values.dtype == torch.float32 and bool(self.filled.all())):
            return self._nearest_faiss(queries, exclude)
        allowed = self.filled.clone()
        allowed[exclude] = False
        best = torch.full((queries.shape[0],), float("inf"), device=queries.device)
        best_idx = torch.full((queries.shape[0],), -1, dtype=torch.long, device=queries.device)
        q = queries.detach().to(self.values.dtype)
        for lo in range(0, self.values.shape[0], self.chunk_size):
            hi = min(lo + self.chunk_size, self.values.shape[0])
            ok = allowed[lo:hi]
            if hardware.on_host(ok) and not ok.any():  # a skip that would sync a GPU
                continue
            d = torch.cdist(q, self.values[lo:hi], p=1.0)  # (Q, n)
            d.masked_fill_(~ok[None, :], float("inf"))
            dmin, arg = d.min(dim=1)
            better = dmin < best
            best = torch.where(better, dmin, best)
            best_idx = torch.where(better, arg + lo, best_idx)
        return best_idx

    def _nearest_faiss(self, queries: Tensor, exclude: Tensor) -> Tensor:
        """The k = |exclude| + 1 nearest rows hold at least one allowed row: the first one."""
        faiss = _faiss()
        faiss.omp_set_num_threads(torch.get_num_threads())
        excluded = torch.zeros(self.values.shape[0], dtype=torch.bool)
        excluded[exclude.cpu()] = True
        k = min(int(excluded.sum()) + 1, self.values.shape[0])
        q = queries.detach().to("cpu", torch.float32).contiguous().numpy()
        _, idx = faiss.knn(q, self.values.numpy(), k, metric=faiss.METRIC_L1)
        cand = torch.from_numpy(idx).long()  # (Q, k), nearest first
        ok = (cand >= 0) & ~excluded[cand.clamp(min=0)]
        first = ok.to(torch.uint8).argmax(dim=1)  # first allowed candidate
        best = cand.gather(1, first[:, None]).squeeze(1)
        return torch.where(ok.any(dim=1), best, torch.full_like(best, -1)).to(queries.device)
