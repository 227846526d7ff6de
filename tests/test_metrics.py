"""The metric schema (src/evaluation/metrics.py): which keys a complete run has, the eval
toggles' defaults, and which metrics are better low."""

from __future__ import annotations

import pytest

from src.evaluation.metrics import (
    ANOMALY_KEYS,
    BASE_KEYS,
    CLUSTER_KEYS,
    EVAL_DEFAULTS,
    eval_settings,
    lower_is_better,
    required_keys,
    task_keys,
)
from tests.conftest import compose_cfg


def test_required_keys_follow_the_dataset_eval_config():
    off = compose_cfg(["eval.after_train=false"])
    assert required_keys(off) == set(BASE_KEYS)
    on = compose_cfg([])  # basicmotions: nominal class, classify, no cv10
    assert required_keys(on) == (set(BASE_KEYS) | set(CLUSTER_KEYS) | set(ANOMALY_KEYS)
                                 | {"classify/acc"})
    cv = compose_cfg(["dataset.eval.cv10=true", "dataset.eval.nominal_class=null"])
    assert required_keys(cv) == (set(BASE_KEYS) | set(CLUSTER_KEYS)
                                 | {"classify/acc", "classify/cv10_acc"})
    # a featurizer is always scored; DTW-1NN only classifies
    raw = compose_cfg(["model=raw", "eval.after_train=false"])
    assert set(CLUSTER_KEYS) <= required_keys(raw)
    dtw = compose_cfg(["model=dtw_knn"])
    assert required_keys(dtw) == set(BASE_KEYS) | {"classify/acc"}


def test_a_toggle_a_dataset_leaves_out_takes_its_default():
    assert eval_settings({}) == EVAL_DEFAULTS
    assert eval_settings(None) == EVAL_DEFAULTS
    assert eval_settings({"cv10": True, "other": 1}) == {**EVAL_DEFAULTS, "cv10": True,
                                                          "other": 1}
    # the defaults: classification only
    assert task_keys({}) == set(CLUSTER_KEYS) | {"classify/acc"}
    assert task_keys({"classify": False}) == set(CLUSTER_KEYS)
    assert task_keys({"nominal_class": "x"}, representations=False) == {"classify/acc"}


def test_a_dataset_config_without_an_eval_block_is_scored_with_the_defaults():
    cfg = compose_cfg(["~dataset.eval"])
    assert "eval" not in cfg.dataset
    assert required_keys(cfg) == set(BASE_KEYS) | set(CLUSTER_KEYS) | {"classify/acc"}


@pytest.mark.parametrize(("key", "low"), [
    ("cluster/dbi", True), ("cluster_test/dbi", True), ("anomaly/fpr95", True),
    ("train_time_s", True), ("eval_time_s", True), ("final/eval_time_s", True),
    ("cluster/nmi", False), ("cluster/silhouette", False), ("anomaly/auroc", False),
    ("anomaly/f1", False), ("classify/acc", False), ("classify/cv10_acc", False),
    ("steps_per_s", False)])
def test_one_rule_for_which_metrics_are_better_low(key, low):
    assert lower_is_better(key) is low
