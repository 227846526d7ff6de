"""Score clusterability of the train representations during training and at its end."""

from __future__ import annotations

import time

import lightning as L
import numpy as np

from src.callbacks.train_reps import train_representations
from src.evaluation.cluster import clusterability


class Clusterability(L.Callback):
    """GMM clusterability (NMI, Silhouette, DBI) of the train representations every
    `every_n_epochs` epochs and at the end of training, logged as cluster/*.

    `final` holds the end-of-training scores, `skipped` the reason for each metric that could
    not be computed (src.evaluation.cluster); `seconds` the time spent scoring (kept out of
    the reported training time, and saved in checkpoints so a resumed run counts it too).
    Under DDP the train set is encoded by all ranks together and scored on rank 0.
    at_end: False skips the end-of-training scoring (src.train does so when eval.after_train
    scores the same representations again: one GMM fit on the train set, not two).
    """

    def __init__(self, every_n_epochs: int, seed: int, at_end: bool = True):
        self.every_n_epochs = every_n_epochs
        self.seed = seed
        self.at_end = at_end
        self.final: dict[str, float] = {}
        self.skipped: dict[str, str] = {}
        self.seconds = 0.0

    def score(self, trainer: L.Trainer, pl_module: L.LightningModule
              ) -> tuple[dict[str, float], dict[str, str]]:
        """(cluster/* scores, {cluster/key: reason} for those that are undefined)."""
        start = time.perf_counter()
        train = trainer.datamodule.train_set
        if train.labels is None:
            return {}, {}
        z = train_representations(trainer, pl_module)
        if not trainer.is_global_zero:
            return {}, {}
        # One component per class present in train (a class only in the test set has none).
        n_clusters = len(np.unique(train.labels))
        scores, skipped = clusterability(z, train.labels, n_clusters, self.seed)
        logged = {f"cluster/{k}": v for k, v in scores.items()}
        for logger in trainer.loggers if logged else []:  # every tracker (src.run.loggers)
            logger.log_metrics(logged, step=trainer.global_step)
        self.seconds += time.perf_counter() - start
        return logged, {f"cluster/{k}": v for k, v in skipped.items()}

    def state_dict(self) -> dict[str, float]:
        return {"seconds": self.seconds}

    def load_state_dict(self, state: dict[str, float]) -> None:
        self.seconds = state["seconds"]

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self.every_n_epochs > 0 and (trainer.current_epoch + 1) % self.every_n_epochs == 0:
            self.score(trainer, pl_module)

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self.at_end:
            self.final, self.skipped = self.score(trainer, pl_module)
