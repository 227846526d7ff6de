"""The metric schema: every key a run's metrics.json can hold, which tasks add which keys,
what a complete run has, the defaults of the dataset `eval` toggles, and which metrics are
better low. The one place for these: src.evaluation.tasks writes the keys, src.run.scoring
and src.experiments (sweeps, records, searches, reports) read them.

    BASE_KEYS          written by src.train for every run, before any evaluation
    cluster/*          clusterability of the train representations (GMM): nmi, silhouette, dbi
    cluster_test/*     the same on the test representations
    anomaly/*          one-class SVM with eval.nominal_class: f1, auroc, fpr95
    classify/acc       RBF SVM on the representations (eval.classify)
    classify/cv10_acc  10-fold cross-validated accuracy on train + test (eval.cv10)
    *_time_s           times, lower is better
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

BASE_KEYS = ("dataset", "model", "seed", "steps", "train_time_s")
CLUSTER_METRICS = ("nmi", "silhouette", "dbi")
CLUSTER_KEYS = tuple(f"{split}/{m}" for split in ("cluster", "cluster_test")
                     for m in CLUSTER_METRICS)
ANOMALY_KEYS = ("anomaly/f1", "anomaly/auroc", "anomaly/fpr95")
CLASSIFY_KEY = "classify/acc"
CV10_KEY = "classify/cv10_acc"

# The dataset `eval` toggles and their defaults: a dataset config sets only what differs
# (a new task adds its toggle here, not to every conf/dataset/*.yaml).
EVAL_DEFAULTS: dict[str, Any] = {
    "nominal_class": None,  # a class name: anomaly detection against it
    "classify": True,       # SVM classification accuracy on test
    "cv10": False,          # with classify: 10-fold CV accuracy too
}

# Metric names (the last part of a key) that are better low; every `*time_s` key too.
LOWER_IS_BETTER = ("dbi", "fpr95")


def lower_is_better(metric: str) -> bool:
    """Whether a lower value of a metrics.json key is better: cluster*/dbi, anomaly/fpr95
    and every time (train_time_s, eval_time_s, ...)."""
    name = metric.rsplit("/", 1)[-1]
    return name in LOWER_IS_BETTER or name.endswith("time_s")


def eval_settings(eval_cfg: Mapping[str, Any] | None) -> dict[str, Any]:
    """A dataset's eval toggles with EVAL_DEFAULTS filled in (its other keys kept)."""
    settings = dict(EVAL_DEFAULTS)
    settings.update({k: eval_cfg[k] for k in (eval_cfg or {})})
    return settings


def task_keys(eval_cfg: Mapping[str, Any] | None, representations: bool = True) -> set[str]:
    """The keys the tasks that `eval_cfg` enables write. representations: False for a label
    predictor (DTW-1NN), which has no representations, so classification alone."""
    ev = eval_settings(eval_cfg)
    keys: set[str] = set()
    if representations:
        keys.update(CLUSTER_KEYS)
        if ev["nominal_class"] is not None:
            keys.update(ANOMALY_KEYS)
    if ev["classify"]:
        keys.add(CLASSIFY_KEY)
        if ev["cv10"]:
            keys.add(CV10_KEY)
    return keys


def required_keys(cfg: Any) -> set[str]:
    """The metrics.json keys of a complete run of `cfg` (a src.train config).

    BASE_KEYS always; when the run is scored (eval.after_train, or a featurizer model, which
    src.train always scores) the keys of every task the dataset's eval config enables
    (task_keys; a label predictor has no cluster/* or anomaly/*). A key listed in
    metrics.json's skipped_metrics (a metric that could not be computed, e.g. Silhouette of
    a single cluster, with its reason) or holding null (runs of older versions) counts as
    present (src.experiments.sweep.missing)."""
    from src.models.kinds import PREDICTOR, is_learned, model_kind

    keys = set(BASE_KEYS)
    if not (cfg.eval.after_train or not is_learned(cfg)):
        return keys
    return keys | task_keys(cfg.dataset.get("eval"), model_kind(cfg) != PREDICTOR)
