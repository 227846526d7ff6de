"""A validation split carved from the training set (`dataset.val_fraction`), for searches.

    with_validation(loader, fraction, seed)   the loader's Splits become
                                              Splits(train = train minus val, test = val)

The published test split is dropped right where the loader returns, before anything sees it:
standardisation statistics, the fixed length of `dataset.length`, training and every score
(clusterability, anomaly detection, classification, "n_test" in metrics.json) then use the
validation series in its place. A hyperparameter search (conf/hparams_search/) therefore
never reads the test set; the final retrain (`hparams.final=true`) runs without
val_fraction, on the whole training set, scored on test.

The split is stratified by class (src.data.series.stratified_split: round(fraction * n_c) of
each class, at least one left in train) and seeded by `dataset.val_seed` (default 0, apart
from the training seed, so every trial and every seed of a search sees the same split).
A set whose series carry groups (SeriesSet.groups: the recording each window of
dataset=recordings was cut from) is split by group instead: stratified over the groups by
each group's most frequent label, every window of a group on the same side, so that no
recording has windows in both train and validation.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np

from src.data.series import DataError, SeriesSet, Splits, stratified_split, subset


def _take(s: Any, idx: np.ndarray, source: str) -> Any:
    if isinstance(s, SeriesSet):
        return subset(s, idx, source=source)
    if hasattr(s, "take"):  # a lazily read store (src.data.packed.PackedSeries)
        return s.take(idx)
    raise DataError(f"{s.source}: dataset.val_fraction needs a SeriesSet or a store with "
                    f"take(), got {type(s).__name__}")


def validation_split(splits: Splits, fraction: float, seed: int) -> Splits:
    """Splits(train minus val, val): `fraction` of each class of splits.train (stratified,
    seeded) as the evaluation set; splits.test is dropped. Raises DataError for a fraction
    outside (0, 1) or a split that leaves no validation series."""
    train = splits.train
    labels = None if train.labels is None else np.asarray(train.labels)
    groups = getattr(train, "groups", None)
    try:
        if groups is None:
            keep, val = stratified_split(labels, float(fraction), int(seed), n=len(train))
        else:
            keep, val = _group_split(labels, np.asarray(groups), float(fraction), int(seed))
    except DataError as e:
        raise DataError(f"dataset.val_fraction={fraction}: {e}") from None
    if val.size == 0:
        raise DataError(f"{train.source}: dataset.val_fraction={fraction} of {len(train)} "
                        "train series leaves no validation series; raise it")
    return Splits(_take(train, keep, f"{train.source} (train minus validation)"),
                  _take(train, val, f"{train.source} (validation, {fraction:g} of train)"),
                  list(splits.skipped))


def _group_split(labels: np.ndarray | None, groups: np.ndarray, fraction: float, seed: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(keep, val) indices of the series (N,) with every series of a group (N,) on one side:
    stratified_split over the distinct groups, each labelled by its most frequent label."""
    uniq, of = np.unique(groups, return_inverse=True)
    group_labels = None
    if labels is not None:
        counts = np.zeros((uniq.size, int(labels.max()) + 1), dtype=np.int64)
        np.add.at(counts, (of, labels), 1)
        group_labels = counts.argmax(axis=1)
    _, val_groups = stratified_split(group_labels, fraction, seed, n=uniq.size)
    in_val = np.isin(of, val_groups)
    return np.flatnonzero(~in_val), np.flatnonzero(in_val)


def _load_validation(loader: Callable[[], Splits], fraction: float, seed: int) -> Splits:
    return validation_split(loader(), fraction, seed)


def with_validation(loader: Callable[[], Splits], fraction: float | None, seed: int = 0
                    ) -> Callable[[], Splits]:
    """The dataset loader with its test split replaced by a validation split of `fraction`
    of train (see validation_split); the loader itself when fraction is None. For
    src.run.build.build_datamodule."""
    if fraction is None:
        return loader
    return functools.partial(_load_validation, loader, float(fraction), int(seed))
