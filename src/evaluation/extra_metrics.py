"""Metrics of one's own, next to the built-in tasks: `eval.metrics` in conf/config.yaml maps
a key prefix to a function (docs/architecture.md, "A new metric").

    eval:
      metrics:
        knn:                              # keys knn/<name>
          _target_: mymetrics.knn_accuracy
          _partial_: true
          k: 5

The function gets the representations and the labels of one run, z_train (N, L),
y_train (N,), z_test (M, L), y_test (M,) (int class indices) and class_names, and returns
{name: number}; every number is recorded as `<prefix>/<name>` in metrics.json, TensorBoard
and the run records. A function that raises ValueError (too few samples, ...) has its
prefix listed in skipped_metrics with the reason; a value that is not a finite number is
listed there too, never recorded as NaN. These keys do not count towards a finished run
(src.evaluation.metrics.required_keys lists only the built-in tasks' keys).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from src.data.series import ConfigError
from src.io.console import stage

log = logging.getLogger(__name__)

BUILT_IN_PREFIXES = ("cluster", "cluster_test", "anomaly", "classify", "final", "train")
MetricFn = Callable[..., Mapping[str, Any]]


def check_prefixes(prefixes: list[str]) -> None:
    """ConfigError for a prefix that would mix its keys with a built-in task's or nest."""
    for p in prefixes:
        if p in BUILT_IN_PREFIXES or "/" in p or not p:
            raise ConfigError(f"eval.metrics.{p}: choose a prefix other than "
                              f"{', '.join(BUILT_IN_PREFIXES)} (and without '/')")


def score_extra(functions: Mapping[str, MetricFn], z_train: np.ndarray, y_train: np.ndarray,
                z_test: np.ndarray, y_test: np.ndarray, class_names: list[str],
                skipped: dict[str, str]) -> dict[str, float]:
    """{prefix/name: value} of every function in `functions` ({prefix: fn}); reasons for the
    ones that could not be computed go to `skipped`."""
    check_prefixes(list(functions))
    out: dict[str, float] = {}
    for prefix, fn in functions.items():
        try:
            with stage(f"scoring: eval.metrics.{prefix}", log):
                values = fn(z_train, y_train, z_test, y_test, class_names)
        except ValueError as e:
            reason = str(e).splitlines()[0] if str(e) else type(e).__name__
            log.warning("eval.metrics.%s skipped: %s", prefix, reason)
            skipped[f"{prefix}/*"] = reason
            continue
        if not isinstance(values, Mapping):
            raise ConfigError(f"eval.metrics.{prefix}: the function returned a "
                              f"{type(values).__name__}; return a dict {{name: number}}")
        for name, value in values.items():
            key = f"{prefix}/{name}"
            try:
                number = float(value)
            except (TypeError, ValueError):
                raise ConfigError(f"eval.metrics.{prefix}: {name} = {value!r} is not a "
                                  "number") from None
            if math.isfinite(number):
                out[key] = number
            else:
                skipped[key] = f"not a finite number ({number})"
    return out
