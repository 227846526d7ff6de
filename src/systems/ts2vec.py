"""The TS2Vec system: two overlapping crops, hierarchical contrast of their common segment, and
(as the reference) an equal-weight running average of the weights for encoding."""

from __future__ import annotations

import copy
from collections.abc import Callable, Iterator

import torch
from torch import Tensor, nn

from src.sampling.crops import CropPair
from src.systems.base import RepresentationSystem


class TS2VecSystem(RepresentationSystem):
    """Trains `net` on CropPairs with `loss(z1, z2)` over the crops' common segment.

    average_weights True (the reference's torch.optim.swa_utils.AveragedModel): `encoder`, the
    module that is evaluated, holds the mean of the initial weights and the weights after every
    optimiser step; False: `encoder` is `net` itself. The optimiser updates `net`.
    """

    def __init__(self, encoder: nn.Module, loss: Callable[[Tensor, Tensor], Tensor],
                 optimizer: Callable[..., torch.optim.Optimizer], average_weights: bool):
        super().__init__(encoder, loss, optimizer)
        self.net = encoder
        self.average_weights = average_weights
        if average_weights:
            self.encoder = copy.deepcopy(encoder).requires_grad_(False)
            self.register_buffer("n_averaged", torch.ones((), dtype=torch.long))
        else:
            self.encoder = encoder

    def compute_loss(self, views: CropPair) -> Tensor:
        z1 = self.net.per_timestep(views.x1, views.lengths1, views.keep1)
        z2 = self.net.per_timestep(views.x2, views.lengths2, views.keep2)
        return self.loss(*views.common(z1, z2))

    @torch.no_grad()
    def on_train_batch_end(self, outputs, batch, batch_idx: int) -> None:
        if not self.average_weights:
            return
        self.n_averaged += 1
        w = 1.0 / float(self.n_averaged)
        for avg, p in zip(self.encoder.parameters(), self.net.parameters(), strict=True):
            avg.lerp_(p, w)

    def trainable_parameters(self) -> Iterator[nn.Parameter]:
        return self.net.parameters()
