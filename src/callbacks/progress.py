"""One progress bar over all training steps (not one per epoch)."""

from __future__ import annotations

import lightning as L
from tqdm.auto import tqdm


class StepProgress(L.Callback):
    """tqdm bar over trainer.max_steps showing epoch and loss."""

    def __init__(self, refresh_every: int):
        self.refresh_every = refresh_every
        self.bar: tqdm | None = None

    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not trainer.is_global_zero:
            return
        total = trainer.max_steps if trainer.max_steps and trainer.max_steps > 0 else None
        self.bar = tqdm(total=total, initial=trainer.global_step, desc="train", unit="step",
                        dynamic_ncols=True, mininterval=1.0)

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, outputs,
                           batch, batch_idx: int) -> None:
        if self.bar is None:
            return
        self.bar.update(trainer.global_step - self.bar.n)
        if trainer.global_step % self.refresh_every == 0 and outputs is not None:
            loss = outputs["loss"] if isinstance(outputs, dict) else outputs
            self.bar.set_postfix(epoch=trainer.current_epoch, loss=f"{float(loss):.4f}",
                                 refresh=False)

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
