"""Per-channel standardisation with train statistics only."""

from __future__ import annotations

import warnings

import numpy as np

from src.data.series import SeriesSet


def channel_stats(train: SeriesSet) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std (C,) of each channel over every valid step of every train series.

    A constant channel (std 0) gets std 1, with a warning naming it.
    """
    allsteps = np.concatenate(train.series, axis=0).astype(np.float64)  # (sum T_i, C)
    mean, std = allsteps.mean(0), allsteps.std(0)
    const = np.nonzero(std == 0)[0]
    if const.size:
        warnings.warn(f"{train.source}: channels {const.tolist()} are constant in the train set; "
                      "they are centred but not scaled", stacklevel=2)
        std[const] = 1.0
    return mean.astype(np.float32), std.astype(np.float32)


def standardise(s: SeriesSet, mean: np.ndarray, std: np.ndarray) -> SeriesSet:
    """A copy of `s` with every channel mapped to (x - mean) / std."""
    return SeriesSet([(x - mean) / std for x in s.series], s.labels, s.class_names,
                     s.source, s.names)
