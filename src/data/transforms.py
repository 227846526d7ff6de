"""Whole-dataset transforms applied by the loader: the fixed-length ablation
(conf/ablation/fixed_length.yaml, `dataset.length`)."""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from src.data.series import SeriesSet, Splits

LENGTH_MODES = ("native", "pad", "resample")



def resample(x: np.ndarray, length: int) -> np.ndarray:
    """(T, C) -> (length, C) by linear interpolation on a common [0, 1] time axis."""
    t = x.shape[0]
    if t == length:
        return x
    if t == 1:
        return np.repeat(x, length, axis=0)
    old, new = np.linspace(0.0, 1.0, t), np.linspace(0.0, 1.0, length)
    return np.stack([np.interp(new, old, x[:, c]) for c in range(x.shape[1])], axis=1
                    ).astype(x.dtype)


def fixed_length(splits: Splits, mode: str | None) -> Splits:
    """The splits with every series brought to one length T, the longest series of train and
    test, for the fixed-length ablation (conf/ablation/fixed_length.yaml).

    mode "native" (or None): unchanged. "pad": right-pad with each channel's train mean (zero
    after standardisation, the paper's zero-padding); the padded steps count as data.
    "resample": linear interpolation to T steps (the paper's Manipulation).
    """
    if mode in (None, "native"):
        return splits
    if mode not in LENGTH_MODES:
        raise ValueError(f"dataset.length={mode!r}; choose one of {LENGTH_MODES}")
    if not isinstance(splits.train, SeriesSet):
        from src.data.series import DataError

        raise DataError(f"{splits.train.source}: dataset.length={mode} needs the series in "
                        "memory; pass it to src.data.pack instead (the store then holds the "
                        "fixed-length series)")
    from src.data.standardise import channel_stats

    length = int(max(splits.train.lengths.max(), splits.test.lengths.max()))
    fill = channel_stats(splits.train)[0]

    def one(x: np.ndarray) -> np.ndarray:
        if mode == "resample":
            return resample(x, length)
        pad = np.broadcast_to(fill, (length - x.shape[0], x.shape[1]))
        return np.concatenate([x, pad.astype(x.dtype)], axis=0)

    def convert(s: SeriesSet) -> SeriesSet:
        return SeriesSet([one(x) for x in s.series], s.labels, s.class_names,
                         f"{s.source} ({mode} to {length})", s.names, s.channels)

    return Splits(convert(splits.train), convert(splits.test), splits.skipped)


def _load_fixed(loader: Callable[[], Splits], mode: str) -> Splits:
    return fixed_length(loader(), mode)


def with_length(loader: Callable[[], Splits], mode: str | None) -> Callable[[], Splits]:
    """The dataset loader, its splits brought to one length by `mode` (dataset.length; see
    fixed_length). For train.py's build_datamodule."""
    if mode in (None, "native"):
        return loader
    if mode not in LENGTH_MODES:
        raise ValueError(f"dataset.length={mode!r}; choose one of {LENGTH_MODES}")
    return functools.partial(_load_fixed, loader, mode)
