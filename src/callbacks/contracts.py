"""What the training driver (src.train) may ask of a callback: an explicit contract, so
the driver names no callback class."""

from __future__ import annotations

from typing import Protocol, runtime_checkable


@runtime_checkable
class ScoresTraining(Protocol):
    """A callback that scores the run while it trains (src.callbacks.clusterability).

    seconds: time spent scoring, kept out of the reported train_time_s.
    final:   the end-of-training scores, merged into metrics.json.
    skipped: {metric: reason} for those that could not be computed (metrics.json
             skipped_metrics)."""

    seconds: float
    final: dict[str, float]
    skipped: dict[str, str]
