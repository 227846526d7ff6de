"""Checkpoints every N steps and every M minutes of training, written atomically to
checkpoints/last.ckpt; a stop by SIGTERM or a first Ctrl-C (SIGINT) saves one at the next
step boundary, a second Ctrl-C stops at once and keeps the last one."""

from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import lightning as L
from lightning.pytorch.utilities.exceptions import SIGTERMException

from src.io.commands import python

# The exit status of a run stopped by a signal: 128 + the signal's number, as a shell reports
# a process killed by it (a scheduler sees a failure, not success).
STOP_STATUS = {"SIGTERM": 128 + signal.SIGTERM, "SIGINT": 128 + signal.SIGINT}


# The clock of the time-based interval (a function, so that tests can replace it).
_now = time.monotonic


class RunStopped(Exception):
    """Training was stopped by a signal; the message says which checkpoint is kept and how to
    resume, `status` is the exit status (STOP_STATUS)."""

    def __init__(self, message: str, status: int):
        super().__init__(message)
        self.status = status


class _StopNow(Exception):
    """Raised out of fit() once the checkpoint of a SIGTERM / first-SIGINT stop is saved."""


def save_atomic(trainer: L.Trainer, path: Path) -> None:
    """trainer.save_checkpoint through a temporary file and os.replace: a run killed while
    writing keeps its previous checkpoint intact. Collective under DDP."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    trainer.save_checkpoint(tmp)
    if trainer.is_global_zero:
        os.replace(tmp, path)
    trainer.strategy.barrier()


def _minutes(value: float | None) -> float:
    """checkpoint.every_minutes as a number of minutes (0: no time-based saves)."""
    if value is None:
        return 0.0
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not math.isfinite(value) or value < 0:
        raise ValueError(f"checkpoint.every_minutes={value!r}: must be a number >= 0 "
                         "(0 saves by steps only)")
    return float(value)


class PeriodicCheckpoint(L.Callback):
    """Save encoder, optimiser, bank, step and callback states every `every_n_steps` steps
    (0 disables) and once `every_minutes` minutes of training have passed since the last
    save (0 or None disables), and at the end of training, before any callback scores the
    run (train.py lists this callback first), so scoring can never cost the trained weights.

    Every save is made at a step boundary, so a time-triggered checkpoint resumes exactly as
    a step-triggered one. A save due on an epoch's last batch is made one batch later:
    Lightning resumes a checkpoint taken mid-epoch exactly (the batch order replays, see
    src.data.sampling_order), but one taken on the last batch would resume without that
    epoch's end hooks (the NN bank refresh).

    SIGTERM (a scheduler's stop) and a first SIGINT (Ctrl-C) during training, in a single
    process: the signal is taken from Lightning (whose own handling ends `fit` as a success,
    or with status 1); training stops at the next point where a periodic save could be
    made, saves there (so `resume=true` continues exactly) and `stopped_by` is set. A second
    Ctrl-C interrupts at once (KeyboardInterrupt, Lightning's handling) and keeps the last
    checkpoint (one taken mid-step would not resume exactly); under DDP the signals are
    Lightning's, and the last checkpoint is kept too. src.train turns any of these stops
    into RunStopped (stop_message).
    """

    def __init__(self, path: str | Path, every_n_steps: int,
                 every_minutes: float | None = None):
        self.path = Path(path)
        self.every_n_steps = every_n_steps
        self.every_minutes = _minutes(every_minutes)
        self._pending = False
        self._ended = False
        self._last_save = 0.0  # _now() at train start or at the last save
        self.stop_requested: str | None = None  # a signal received, its stop not yet made
        self.stopped_by: str | None = None  # the signal that stopped training
        self.stop_step: int | None = None  # the step training stopped at
        self.saved_step: int | None = None  # the step of the checkpoint on disk (None: none)

    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self.saved_step = trainer.global_step if self.path.exists() else None  # resumed
        self._last_save = _now()
        if trainer.world_size == 1 and threading.current_thread() is threading.main_thread():
            # after Lightning's own handler; its teardown restores the ones before fit
            signal.signal(signal.SIGTERM, self._on_signal)
            signal.signal(signal.SIGINT, self._on_signal)

    def _on_signal(self, signum: int, frame: Any) -> None:
        """SIGTERM, or a first SIGINT: stop at the next step boundary, saved. A second SIGINT
        (or one after the stop was saved) stops at once: KeyboardInterrupt."""
        name = signal.Signals(signum).name
        if name == "SIGINT" and (self.stop_requested or self.stopped_by):
            signal.signal(signal.SIGINT, signal.default_int_handler)
            raise KeyboardInterrupt
        if self.stop_requested is None:
            self.stop_requested = name
        if name == "SIGINT":
            kept = ("without a checkpoint" if self.saved_step is None
                    else f"keeping the checkpoint of step {self.saved_step}")
            print(f"\nCtrl-C: saving a checkpoint at the next step boundary, then stopping "
                  f"(Ctrl-C again stops at once, {kept})", file=sys.stderr, flush=True)

    def _save(self, trainer: L.Trainer) -> None:
        save_atomic(trainer, self.path)
        self.saved_step = trainer.global_step
        self._last_save = _now()

    def _due(self, step: int) -> bool:
        """Whether a periodic save is due after `step`: by steps, or by time."""
        if self.every_n_steps > 0 and step % self.every_n_steps == 0:
            return True
        return self.every_minutes > 0 and _now() - self._last_save >= 60.0 * self.every_minutes

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, outputs,
                           batch, batch_idx: int) -> None:
        if not (self._due(trainer.global_step) or self._pending or self.stop_requested):
            return
        last = batch_idx + 1 >= trainer.num_training_batches
        if last and trainer.num_training_batches > 1:
            self._pending = True
            return
        self._pending = False
        self._save(trainer)
        if self.stop_requested:
            self._stop(trainer, self.stop_requested)
            raise _StopNow

    def _stop(self, trainer: L.Trainer, by: str) -> None:
        self.stopped_by, self.stop_step = by, trainer.global_step

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._ended = True
        self._save(trainer)
        if self.stop_requested:  # the signal came on the last steps: trained, not scored
            self._stop(trainer, self.stop_requested)

    def on_exception(self, trainer: L.Trainer, pl_module: L.LightningModule,
                     exception: BaseException) -> None:
        if isinstance(exception, KeyboardInterrupt):
            self._stop(trainer, "SIGINT")
        elif isinstance(exception, SIGTERMException):
            self._stop(trainer, "SIGTERM")

    def stop_message(self, run_dir: Path) -> RunStopped:
        """The RunStopped of a stopped training (stopped_by set): the step it stopped at, the
        checkpoint kept, the command that continues it."""
        head = f"stopped by {self.stopped_by} at step {self.stop_step}: "
        kept = (f"the checkpoint of step {self.saved_step}" if self.saved_step is not None
                else "the checkpoint")
        if self.saved_step is None and not self.path.exists():
            return RunStopped(
                head + f"no checkpoint was saved yet (checkpoint.every_n_steps="
                f"{self.every_n_steps}, checkpoint.every_minutes={self.every_minutes:g}); "
                f"start the run again with overwrite=true "
                f"hydra.run.dir={run_dir}", STOP_STATUS[self.stopped_by])
        return RunStopped(
            head + f"{kept} is kept in {self.path}; continue "
            f"the run with: {python()} -m src.train resume=true hydra.run.dir={run_dir}",
            STOP_STATUS[self.stopped_by])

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
