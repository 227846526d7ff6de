"""Checks shared by every system's training step."""

from __future__ import annotations

import lightning as L
import torch
from torch import Tensor

from src.machine import hardware


def require_finite(loss: Tensor, system: L.LightningModule) -> None:
    """Stop training with one clear message when the loss is NaN or infinite.

    On the CPU every step is checked. On a GPU the check would read the loss back to the
    host at every step, so a device-side flag gathers the steps' results and is read every
    `trainer.log_every_n_steps` steps, when logging syncs anyway: training stops at most
    that many steps after the bad one. train.py turns the FloatingPointError into a one-line
    exit that names the checkpoint kept (the last one saved before the bad step).
    """
    step = system.global_step + 1
    bad = ~torch.isfinite(loss.detach())
    if not hardware.on_host(loss):
        pending = getattr(system, "_nonfinite_since", None)
        system._nonfinite = bad if pending is None else system._nonfinite | bad
        system._nonfinite_since = pending or step
        every = system._trainer.log_every_n_steps if system._trainer is not None else 1
        if step % max(int(every), 1):
            return
        bad, first = system._nonfinite, system._nonfinite_since
        system._nonfinite_since = None
        if bool(bad):
            raise FloatingPointError(
                f"non-finite training loss in steps {first}-{step} (epoch "
                f"{system.current_epoch}); try a lower model.optimizer.lr; the last checkpoint "
                "is kept")
        return
    if bool(bad):
        raise FloatingPointError(
            f"non-finite training loss {float(loss.detach())} at step {step} "
            f"(epoch {system.current_epoch}); try a lower model.optimizer.lr; "
            "the last checkpoint is kept")
