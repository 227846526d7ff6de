"""Checkpoints every N steps, written atomically to checkpoints/last.ckpt."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import lightning as L


def save_atomic(trainer: L.Trainer, path: Path) -> None:
    """trainer.save_checkpoint through a temporary file and os.replace: a run killed while
    writing keeps its previous checkpoint intact. Collective under DDP."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    trainer.save_checkpoint(tmp)
    if trainer.is_global_zero:
        os.replace(tmp, path)
    trainer.strategy.barrier()


class PeriodicCheckpoint(L.Callback):
    """Save encoder, optimiser, bank, step and callback states every `every_n_steps` steps
    (0 disables), and at the end of training, before any callback scores the run (train.py
    lists this callback first), so scoring can never cost the trained weights.

    A save due on an epoch's last batch is made one batch later: Lightning resumes a
    checkpoint taken mid-epoch exactly (the batch order replays, see
    src.data.sampling_order), but one taken on the last batch would resume without that
    epoch's end hooks (the NN bank refresh).
    """

    def __init__(self, path: str | Path, every_n_steps: int):
        self.path = Path(path)
        self.every_n_steps = every_n_steps
        self._pending = False
        self._ended = False

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, outputs,
                           batch, batch_idx: int) -> None:
        due = self.every_n_steps > 0 and trainer.global_step % self.every_n_steps == 0
        if not (due or self._pending):
            return
        last = batch_idx + 1 >= trainer.num_training_batches
        if last and trainer.num_training_batches > 1:
            self._pending = True
            return
        self._pending = False
        save_atomic(trainer, self.path)

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._ended = True
        save_atomic(trainer, self.path)

    def on_save_checkpoint(self, trainer: L.Trainer, pl_module: L.LightningModule,
                           checkpoint: dict[str, Any]) -> None:
        """A run that reaches max_steps inside an epoch ends with Lightning counting that
        epoch as completed; the final checkpoint stores it as the unfinished epoch it is, so
        `resume=true trainer.max_steps=<more>` continues it exactly like a longer run."""
        if not self._ended:
            return
        fit = checkpoint["loops"]["fit_loop"]
        done = fit["epoch_loop.batch_progress"]["current"]["completed"]
        epochs = fit["epoch_progress"]
        if 0 < done < trainer.num_training_batches and \
                epochs["current"]["completed"] == epochs["current"]["started"]:
            for part in ("total", "current"):
                epochs[part]["processed"] -= 1
                epochs[part]["completed"] -= 1
            checkpoint["epoch"] -= 1
