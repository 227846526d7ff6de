"""Refresh the NN bank with the train-set representations at each epoch end."""

from __future__ import annotations

import time

import lightning as L
import torch

from src.callbacks.train_reps import train_representations


class BankRefresh(L.Callback):
    """Epoch-mode bank (the paper's reading): S = train-set representations of the previous
    epoch. Refreshes are skipped while the bank cannot be read yet (before the warm-up's
    last epoch), which changes nothing in the training. previous_epoch mode: the positive-crop
    representations written during the epoch (the system's staging table) become S.

    every_n_steps (`model.bank.refresh_every_n_steps`): refresh after every n-th step instead
    of at epoch ends, for data so large that an epoch is long or never ends within max_steps
    (the "previous epoch" becomes the previous n steps). Each refresh's wall time is logged as
    `bank/refresh_s`.
    """

    def __init__(self, every_n_steps: int | None = None):
        if every_n_steps is not None and every_n_steps < 1:
            raise ValueError(f"model.bank.refresh_every_n_steps must be >= 1 or null; got "
                             f"{every_n_steps}")
        self.every_n_steps = every_n_steps

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, outputs,
                           batch, batch_idx: int) -> None:
        if self.every_n_steps is not None and trainer.global_step % self.every_n_steps == 0:
            self.refresh(trainer, pl_module, steps_ahead=self.every_n_steps)

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self.every_n_steps is None:
            self.refresh(trainer, pl_module, steps_ahead=None)

    @staticmethod
    def needed(trainer: L.Trainer, pl_module: L.LightningModule, steps_ahead: int | None
               ) -> bool:
        """Whether the bank made now is read before the next refresh: the steps it serves
        (global indices global_step .. global_step + ahead - 1) reach the NN start step."""
        if steps_ahead is None and pl_module.nn_warmup_steps is None:
            return trainer.current_epoch + 1 >= pl_module.nn_start_epoch
        per_epoch = max(int(trainer.num_training_batches), 1)
        ahead = steps_ahead or per_epoch
        return trainer.global_step + ahead > pl_module.nn_start_step(per_epoch)

    def refresh(self, trainer: L.Trainer, pl_module: L.LightningModule,
                steps_ahead: int | None) -> None:
        """Make S current; skipped while the NN positive cannot start before the next
        refresh (steps_ahead: steps to it; None: the next epoch end)."""
        if getattr(pl_module, "bank", None) is None:
            return  # a method without an NN bank
        if not pl_module.nn_enabled or pl_module.bank_mode == "online":
            return
        if pl_module.bank_mode == "epoch" and not self.needed(trainer, pl_module, steps_ahead):
            return
        start = time.perf_counter()
        if pl_module.bank_mode == "previous_epoch":  # the crops written since the last refresh
            pl_module.bank.values.copy_(pl_module.staging.values)
            pl_module.bank.filled.copy_(pl_module.staging.filled)
        else:
            z = train_representations(trainer, pl_module)
            pl_module.bank.replace_all(torch.from_numpy(z).to(pl_module.bank.values.device))
        pl_module.log("bank/refresh_s", time.perf_counter() - start, on_step=steps_ahead is not None,
                      on_epoch=steps_ahead is None, batch_size=1)
