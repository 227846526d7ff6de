"""Encode whole sets of series with a trained encoder: the one encoding loop of the package."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from src.data.datamodule import collate
from src.data.series import SeriesSet
from src.models.contracts import PerStepEncoder

# Row-steps (series x padded steps) of one encoding batch, at most (a single longer series
# is its own batch): bounds the padded input (B, T, C) and, with per_timestep, the output
# (B, T, L) whatever the lengths; the causal CNN chunks its activations further
# (model.encoder.chunk_steps). Instance and per-step outputs.
ENCODE_ROW_STEPS = 1 << 22
PER_STEP_ROW_STEPS = 1 << 20


def length_batches(lengths: np.ndarray, batch_size: int, row_steps: int) -> list[np.ndarray]:
    """Indices of the series (N,) in batches, shortest first: at most batch_size series and
    row_steps padded row-steps (count x longest) each; a series longer than row_steps alone."""
    order = np.argsort(lengths, kind="stable")
    batches, lo = [], 0
    while lo < len(order):
        hi = lo + 1
        while (hi < len(order) and hi - lo < batch_size
               and (hi - lo + 1) * int(lengths[order[hi]]) <= row_steps):
            hi += 1
        batches.append(order[lo:hi])
        lo = hi
    return batches


@torch.no_grad()
def encode_series(encoder: nn.Module, series_set: SeriesSet, batch_size: int,
                  per_timestep: bool = False, progress: bool = False,
                  device: torch.device | str | None = None) -> np.ndarray | list[np.ndarray]:
    """Representations of every series of a (standardised) set, in the set's order.

    Instance representations (N, L) float32, or with per_timestep a list of N (T_i, L)
    arrays (for TS-Rep's causal encoder, step t represents the series cut at t). Batched
    shortest first (less padding; the result does not depend on the batching), at most
    batch_size series and ENCODE_ROW_STEPS (per_timestep: PER_STEP_ROW_STEPS) padded
    row-steps per batch, so memory does not grow with the longest series, in eval mode
    without gradients (the encoder's mode is restored); `progress` shows a bar over the
    series when there is more than one batch. The one encoding loop of the package:
    evaluation, src.encode, the API and the NN bank all use it.
    """
    was_training = encoder.training
    encoder.eval()
    if per_timestep and not isinstance(encoder, PerStepEncoder):
        raise ValueError(f"{type(encoder).__name__} has no per-step output (per_timestep)")
    device = device or next(encoder.parameters()).device
    lengths = series_set.lengths
    n = len(series_set)
    out: Any = [None] * n if per_timestep else np.empty((n, encoder.out_dim), dtype=np.float32)
    bar = tqdm(total=n, unit="series", desc="encode", disable=not progress or n <= batch_size,
               dynamic_ncols=True, mininterval=0.5)
    try:
        for idx in length_batches(lengths, batch_size,
                                  PER_STEP_ROW_STEPS if per_timestep else ENCODE_ROW_STEPS):
            b = collate(series_set, idx.tolist()).to(device)
            if per_timestep:
                z = encoder.per_timestep(b.x, b.lengths).float().cpu().numpy()  # (B, T, L)
                for j, i in enumerate(idx):
                    out[i] = z[j, :lengths[i]].copy()  # not a view holding the batch
            else:
                out[idx] = encoder(b.x, b.lengths).float().cpu().numpy()
            bar.update(len(idx))
    finally:
        bar.close()
        encoder.train(was_training)
    return out


def encode_set(encoder: nn.Module, series_set: SeriesSet, batch_size: int) -> np.ndarray:
    """Instance representations (N, L) float32 of every series, in the set's order
    (encode_series without per-step output or progress bar)."""
    return encode_series(encoder, series_set, batch_size)
