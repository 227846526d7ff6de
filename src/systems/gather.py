"""Rows of every DDP rank, with gradients, on torch.distributed's public collectives."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
import torch.distributed as dist
from torch import Tensor

if TYPE_CHECKING:
    import lightning as L


class _GatherRows(torch.autograd.Function):
    """(B, ...) rows of this rank -> (world * B, ...) of every rank, in rank order. The
    backward sums each rank's gradient of the gathered rows and keeps this rank's B rows (as
    the deprecated torch.distributed.nn.functional.all_gather; all_reduce, which gloo has,
    instead of a reduce_scatter, which it lacks). Every rank must pass the same B."""

    @staticmethod
    def forward(ctx, x: Tensor) -> Tensor:  # noqa: D102
        parts = [torch.empty_like(x) for _ in range(dist.get_world_size())]
        dist.all_gather(parts, x.contiguous())
        return torch.cat(parts)

    @staticmethod
    def backward(ctx, grad: Tensor) -> Tensor:  # noqa: D102
        grad = grad.contiguous()
        dist.all_reduce(grad)
        b = grad.shape[0] // dist.get_world_size()
        return grad[dist.get_rank() * b:(dist.get_rank() + 1) * b]


def gather_with_grad(x: Tensor) -> Tensor:
    """Every rank's rows of x (B, ...): -> (world * B, ...), differentiable."""
    return _GatherRows.apply(x)


def all_rows(x: torch.Tensor) -> torch.Tensor:
    """Every rank's rows of x (B, ...), in rank order: -> (world * B, ...); no gradient.
    torch.distributed.all_gather itself (LightningModule.all_gather calls the deprecated
    torch.distributed.nn.functional.all_gather)."""
    parts = [torch.empty_like(x) for _ in range(torch.distributed.get_world_size())]
    torch.distributed.all_gather(parts, x.contiguous())
    return torch.cat(parts)


def gather_rows(pl_module: L.LightningModule, index: torch.Tensor, z: torch.Tensor,
                n: int) -> tuple[torch.Tensor, torch.Tensor]:
    """All ranks' (index (B,), z (B, L)) rows, duplicates dropped: -> (index (M,), z (M, L)).

    Single process: returned as given. Collective under DDP: every rank must call it.
    """
    if pl_module._trainer is None or pl_module.trainer.world_size == 1:
        return index, z
    all_index, all_z = all_rows(index), all_rows(z)
    keep = torch.zeros(n, dtype=torch.bool, device=all_index.device)
    first = torch.full((n,), -1, dtype=torch.long, device=all_index.device)
    # first occurrence of each train index
    order = torch.arange(len(all_index), device=all_index.device)
    first.scatter_reduce_(0, all_index, order, reduce="amin", include_self=False)
    keep[all_index] = True
    rows = first[keep]
    return all_index[rows], all_z[rows]
