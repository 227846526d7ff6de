"""Encode whole sets of series with a trained encoder."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from src.data.datamodule import collate
from src.data.series import SeriesSet


@torch.no_grad()
def encode_set(encoder: nn.Module, series_set: SeriesSet, batch_size: int) -> np.ndarray:
    """Instance representations (N, L) of every series, in the set's order.

    Series are batched shortest first (less padding; the result does not depend on the
    batching) in eval mode without gradients; the encoder's mode is restored afterwards.
    """
    was_training = encoder.training
    encoder.eval()
    device = next(encoder.parameters()).device
    order = np.argsort(series_set.lengths, kind="stable")
    out = np.empty((len(series_set), encoder.out_dim), dtype=np.float32)
    try:
        for lo in range(0, len(order), batch_size):
            idx = order[lo:lo + batch_size]
            b = collate(series_set, idx.tolist()).to(device)
            out[idx] = encoder(b.x, b.lengths).float().cpu().numpy()
    finally:
        encoder.train(was_training)
    return out
