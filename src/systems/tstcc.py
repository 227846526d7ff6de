"""The TS-TCC system: encoder features of the weak and strong views, temporal contrasting in
both directions, contextual contrasting of the projected contexts."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from src.models.tstcc import TemporalContrast
from src.sampling.crops import AugmentedPair
from src.systems.base import RepresentationSystem


class TSTCCSystem(RepresentationSystem):
    """Trains a TSTCCEncoder on AugmentedPairs with
    `loss(preds_ws, targets_ws, preds_sw, targets_sw, proj_w, proj_s)`.

    Features are L2-normalised per step (as the reference). Each direction draws its own
    context end: one u ~ U[0, 1) per batch, t_i = floor(u (T'_i - k)) within each series'
    feature length T'_i (on equal lengths the reference's randint(T' - k)); the horizon is
    k = min(timesteps, shortest T' - 1). temporal_contrast is called with channels=out_dim.
    """

    def __init__(self, encoder: nn.Module, loss: Callable[..., Tensor],
                 optimizer: Callable[..., torch.optim.Optimizer], seed: int,
                 temporal_contrast: Callable[..., TemporalContrast]):
        super().__init__(encoder, loss, optimizer)
        self.tc = temporal_contrast(channels=encoder.out_dim)
        self.tc_generator = torch.Generator().manual_seed(seed + 2)

    def context_ends(self, lengths: Tensor, k: int) -> Tensor:
        u = torch.rand((), generator=self.tc_generator).to(lengths.device)
        return (u * (lengths - k)).long().clamp(max=lengths - k - 1)

    def compute_loss(self, views: AugmentedPair) -> Tensor:
        h_w, lengths = self.encoder.features(views.x1, views.lengths)
        h_s, _ = self.encoder.features(views.x2, views.lengths)
        h_w, h_s = F.normalize(h_w, dim=1), F.normalize(h_s, dim=1)
        k = min(self.tc.timesteps, int(lengths.min()) - 1)
        if k < 1:
            raise ValueError("TS-TCC needs >= 2 feature steps per series; the encoder gives "
                             f"{int(lengths.min())}")
        preds_ws, targets_ws, proj_w = self.tc(h_w, h_s, self.context_ends(lengths, k), k)
        preds_sw, targets_sw, proj_s = self.tc(h_s, h_w, self.context_ends(lengths, k), k)
        return self.loss(preds_ws, targets_ws, preds_sw, targets_sw, proj_w, proj_s)

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint["tc_generator"] = self.tc_generator.get_state()

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        if "tc_generator" in checkpoint:
            self.tc_generator.set_state(checkpoint["tc_generator"])
