"""Train-set representations at the current step, shared by the callbacks that need them."""

from __future__ import annotations

import lightning as L
import numpy as np

from src.represent import encode_set


def train_representations(trainer: L.Trainer, pl_module: L.LightningModule) -> np.ndarray:
    """(N_train, L) representations of the standardised train set with the current weights.

    Encoded once per global step however many callbacks ask (eval mode, no grad).
    """
    cache = getattr(pl_module, "_train_reps_cache", None)
    if cache is not None and cache[0] == trainer.global_step:
        return cache[1]
    dm = trainer.datamodule
    z = encode_set(pl_module.encoder, dm.train_set, dm.eval_batch_size)
    pl_module._train_reps_cache = (trainer.global_step, z)
    return z
