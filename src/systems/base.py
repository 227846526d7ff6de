"""The base of every trained system: a new method is its loss, its views and a config.

A subclass sets up its own modules after `super().__init__(encoder, loss, optimizer)` and
implements `compute_loss(views) -> scalar`; the base gives forward (the encoder's instance
representations), the training step (loss, finite check, `train/loss`) and the optimiser.
Data-dependent constructor arguments are declared in `data_args` (e.g. ("n_train",)) and
given by src.run.build.build_system; everything else comes from the system's config.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any, ClassVar

import lightning as L
import torch
from torch import Tensor, nn

from src.systems.finite_loss import require_finite
from src.systems.memory_budget import check_memory

# What build_system can give a system besides encoder, loss and optimizer.
DATA_ARGS = ("n_train",)


def _own_layout(grad: Tensor) -> Tensor:
    """A gradient in the standard (contiguous) strides of its parameter."""
    return grad.clone(memory_format=torch.contiguous_format)


class RepresentationSystem(L.LightningModule):
    """encoder: the module evaluated downstream, forward(x (B, T, C), lengths (B,)) -> (B, L);
    loss: the method's pure loss function; optimizer: a factory params -> Optimizer.

    data_args: names from DATA_ARGS that this system's constructor takes (n_train: the
    number of train series, for a bank of their representations)."""

    data_args: ClassVar[tuple[str, ...]] = ()

    def __init__(self, encoder: nn.Module, loss: Callable[..., Tensor],
                 optimizer: Callable[..., torch.optim.Optimizer]):
        super().__init__()
        self.encoder = encoder
        self.loss = loss
        self.optimizer_factory = optimizer

    def forward(self, x: Tensor, lengths: Tensor) -> Tensor:
        """Instance representations: x (B, T, C), lengths (B,) -> (B, L)."""
        return self.encoder(x, lengths)

    def compute_loss(self, views: Any) -> Tensor:
        """The method's loss on one batch of views (scalar)."""
        raise NotImplementedError(f"{type(self).__name__} must implement compute_loss")

    def setup(self, stage: str) -> None:
        """Before fit: refuse a training step that cannot fit in memory (after the
        datamodule's own setup, which Lightning calls first)."""
        datamodule = getattr(self._trainer, "datamodule", None) if self._trainer else None
        if stage == "fit" and hasattr(datamodule, "train_set"):
            check_memory(datamodule, self)

    def on_fit_start(self) -> None:
        """Under DDP: the gradient of a weight with a size-1 dimension (the residual's 1x1
        conv, (C_out, C_in, 1)) comes out of the conv backward with another stride on that
        dimension (C_in instead of 1); the same memory layout, but DDP compares strides and
        warns "Grad strides do not match bucket view strides" on every rank. Such gradients
        are given their parameter's own strides (a copy of a few kB per step)."""
        if self.trainer.world_size > 1:
            for p in self.parameters():
                if p.requires_grad and 1 in p.shape:
                    p.register_hook(_own_layout)

    def training_step(self, views: Any, batch_idx: int) -> Tensor:
        loss = self.compute_loss(views)
        require_finite(loss, self)
        self.log("train/loss", loss, prog_bar=True, batch_size=len(views.batch))
        return loss

    def transfer_batch_to_device(self, batch: Any, device: torch.device, dataloader_idx: int
                                 ) -> Any:
        """Lightning's move to the device, keeping a CPU copy of a view batch's lengths
        (`host_lengths`, read on the host to plan length buckets without a device sync)."""
        moved = super().transfer_batch_to_device(batch, device, dataloader_idx)
        if device.type != "cpu" and getattr(batch, "host_lengths", False) is None:
            moved.host_lengths = batch.lengths  # the CPU tensor the collate made
        return moved

    def trainable_parameters(self) -> Iterator[nn.Parameter]:
        """What the optimiser updates (all parameters by default)."""
        return self.parameters()

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return self.optimizer_factory(self.trainable_parameters())
