"""Checks shared by every system's training step."""

from __future__ import annotations

import lightning as L
import torch
from torch import Tensor


def require_finite(loss: Tensor, system: L.LightningModule) -> None:
    """Stop training with one clear message when the loss is NaN or infinite.

    train.py turns the FloatingPointError into a one-line exit that names the checkpoint
    kept (the last one saved before the bad step).
    """
    if not torch.isfinite(loss):
        raise FloatingPointError(
            f"non-finite training loss {float(loss.detach())} at step {system.global_step + 1} "
            f"(epoch {system.current_epoch}); try a lower model.optimizer.lr; "
            "the last checkpoint is kept")
