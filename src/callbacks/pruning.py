"""Optuna pruning for a search trial: the objective reported at intervals, the run stopped
cleanly when the study's pruner says so.

conf/hparams_search/common.yaml adds it as callbacks.pruning (a learned method's trial; a
featurizer has no training to prune). The sweeper (src.experiments.optuna_sweeper) passes
the trial as hparams.study / hparams.storage / hparams.trial; outside a search trial is
null and the callback does nothing.

Reported value: for an objective cluster_test/<m> (the default, validation NMI), GMM
clusterability of the validation split's representations with one component per class
(the run's test_set in a search is the validation split carved from train:
src.data.val_split); for cluster/<m>, the train representations'. Other objectives
(classify/*, anomaly/*) are not computed during training: the callback reports nothing and
the trial is never pruned (a note says so once).

A pruned trial stops at the next step (trainer.should_stop), is checkpointed and scored as a
finished run of fewer steps, and writes `pruned_at_step` into metrics.json (as a
ScoresTraining callback's `final`), from which the sweeper tells Optuna PRUNED.
"""

from __future__ import annotations

import time
from typing import Any

import lightning as L
import numpy as np

from src.callbacks.train_reps import train_representations
from src.evaluation.cluster import clusterability
from src.models.represent import encode_set

PRUNED_KEY = "pruned_at_step"
REPORTED = ("cluster_test/", "cluster/")


def load_trial(storage: str, study: str, trial: int, pruner: Any = None) -> Any:
    """The running optuna.trial.Trial number `trial` of the study, for report/should_prune."""
    import optuna

    kwargs = {"connect_args": {"timeout": 120}} if storage.startswith("sqlite") else {}
    rdb = optuna.storages.RDBStorage(storage, engine_kwargs=kwargs)  # workers share SQLite
    # None would give Optuna's default, a MedianPruner: no pruner means no pruning
    s = optuna.load_study(study_name=study, storage=rdb,
                          pruner=pruner if pruner is not None else optuna.pruners.NopPruner())
    trial_id = s._storage.get_trial_id_from_study_id_trial_number(s._study_id, int(trial))
    return optuna.trial.Trial(s, trial_id)


class OptunaPruning(L.Callback):
    """Every `every_n_steps` training steps: score the objective, trial.report(value, step),
    and stop the run when trial.should_prune() (pruner: an optuna pruner, None: report only).

    final: {pruned_at_step: step} once pruned (merged into metrics.json); skipped: {};
    seconds: the time spent scoring (kept out of train_time_s)."""

    def __init__(self, objective: str, every_n_steps: int, seed: int,
                 storage: str | None = None, study: str | None = None,
                 trial: int | None = None, pruner: Any = None) -> None:
        self.objective = objective
        self.every_n_steps = int(every_n_steps)
        self.seed = seed
        self.trial = (load_trial(storage, study, trial, pruner)
                      if storage and study and trial is not None else None)
        self.active = self.trial is not None and objective.startswith(REPORTED) \
            and self.every_n_steps > 0
        if self.trial is not None and not self.active:
            print(f"pruning: {objective} is computed only after training; trial {trial} "
                  "runs to its end", flush=True)
        self.final: dict[str, float] = {}
        self.skipped: dict[str, str] = {}
        self.seconds = 0.0
        self.reported: dict[int, float] = {}

    def value(self, trainer: L.Trainer, pl_module: L.LightningModule) -> float | None:
        """The objective at this step (None when undefined)."""
        dm = trainer.datamodule
        split, metric = self.objective.split("/", 1)
        if split == "cluster":
            data, z = dm.train_set, train_representations(trainer, pl_module)
            n_clusters = len(np.unique(data.labels))
        else:
            data = dm.test_set  # the validation split in a search
            was_training = pl_module.encoder.training
            z = encode_set(pl_module.encoder, data, dm.eval_batch_size)  # (N_val, L)
            pl_module.encoder.train(was_training)
            n_clusters = len(data.class_names) if data.class_names else len(np.unique(data.labels))
        if data.labels is None:
            return None
        scores, _ = clusterability(z, data.labels, n_clusters, self.seed)
        v = scores.get(metric)
        return float(v) if v is not None and np.isfinite(v) else None

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule,
                           outputs: Any, batch: Any, batch_idx: int) -> None:
        step = trainer.global_step
        if not self.active or self.final or step % self.every_n_steps or step in self.reported:
            return
        if step >= (trainer.max_steps or 0) > 0:  # the last step: the run ends anyway
            return
        start = time.perf_counter()
        v = self.value(trainer, pl_module)
        self.seconds += time.perf_counter() - start
        if v is None:
            return
        self.reported[step] = v
        self.trial.report(v, step)
        if self.trial.should_prune():
            self.trial.set_user_attr(PRUNED_KEY, step)
            self.final = {PRUNED_KEY: step}
            trainer.should_stop = True
            print(f"pruning: trial {self.trial.number} pruned at step {step} "
                  f"({self.objective} = {v:.4g})", flush=True)

    def state_dict(self) -> dict[str, Any]:
        return {"seconds": self.seconds}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.seconds = state.get("seconds", 0.0)
