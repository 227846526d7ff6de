"""One progress bar over all training steps (not one per epoch), and one line early in the
run with the thread count and the speed it reaches (src/io/console.py has the stage lines of
the other long steps)."""

from __future__ import annotations

import logging
import time

import lightning as L
from tqdm.auto import tqdm

from src.io.console import duration as _duration

log = logging.getLogger(__name__)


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
        self._close()

    def on_exception(self, trainer: L.Trainer, pl_module: L.LightningModule,
                     exception: BaseException) -> None:
        """A run that stops on an error closes its bar now (while the output is still the
        run's), not when the interpreter exits and tqdm's finaliser prints it."""
        self._close()

    def teardown(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        self._close()

    def _close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


class EarlySpeed(L.Callback):
    """Log one line once `steps` steps or `seconds` seconds (whichever comes first) have
    passed after the first step (which sets up the kernels, so is not counted): the thread
    count and why (`note`), the steps/s reached and the time the remaining steps would take
    at that speed. Logged through `logging` (Hydra's job logging: the console and
    train.log); at the end of training if the run is shorter."""

    def __init__(self, note: str, steps: int = 20, seconds: float = 10.0):
        self.note, self.steps, self.seconds = note, steps, seconds
        self._start: tuple[int, float] | None = None
        self.line: str | None = None  # the line logged (None: not yet)

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, outputs,
                           batch, batch_idx: int) -> None:
        if self.line is not None or not trainer.is_global_zero:
            return
        now = time.perf_counter()
        if self._start is None:
            self._start = (trainer.global_step, now)
            return
        done, elapsed = trainer.global_step - self._start[0], now - self._start[1]
        if done >= self.steps or elapsed >= self.seconds:
            self._log(trainer, done, elapsed)

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self.line is None and self._start is not None and trainer.is_global_zero:
            done = trainer.global_step - self._start[0]
            if done > 0:
                self._log(trainer, done, time.perf_counter() - self._start[1])

    def _log(self, trainer: L.Trainer, done: int, elapsed: float) -> None:
        rate = done / elapsed if elapsed > 0 else float("inf")
        line = f"{self.note}; {rate:.1f} steps/s over steps {self._start[0] + 1}-{trainer.global_step}"
        left = (trainer.max_steps or 0) - trainer.global_step
        if left > 0 and rate > 0:
            line += f" ({left} steps left: about {_duration(left / rate)})"
        self.line = line
        log.info(line)
