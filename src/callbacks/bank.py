"""Refresh the NN bank with the train-set representations at each epoch end."""

from __future__ import annotations

import lightning as L
import torch

from src.callbacks.train_reps import train_representations


class BankRefresh(L.Callback):
    """Epoch-mode bank (the paper's reading): S = train-set representations of the previous
    epoch. Refreshes are skipped while the bank cannot be read yet (before the warm-up's
    last epoch), which changes nothing in the training. previous_epoch mode: the positive-crop
    representations written during the epoch (the system's staging table) become S."""

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if getattr(pl_module, "bank", None) is None:
            return  # a method without an NN bank
        if not pl_module.nn_enabled or pl_module.bank_mode == "online":
            return
        if pl_module.bank_mode == "previous_epoch":  # the crops written during this epoch
            pl_module.bank.values.copy_(pl_module.staging.values)
            pl_module.bank.filled.copy_(pl_module.staging.filled)
            return
        if trainer.current_epoch + 1 < pl_module.nn_start_epoch:
            return
        z = train_representations(trainer, pl_module)
        pl_module.bank.replace_all(torch.from_numpy(z).to(pl_module.bank.values.device))
