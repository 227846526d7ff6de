"""The batch container: right-zero-padded series with their lengths."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor


@dataclass
class SeriesBatch:
    """x (B, T, C) float32 right-zero-padded, lengths (B,) int64, labels (B,) int64 (-1 when
    unlabelled), index (B,) int64 positions in the source SeriesSet."""

    x: Tensor
    lengths: Tensor
    labels: Tensor
    index: Tensor

    def to(self, device: torch.device | str) -> SeriesBatch:
        return SeriesBatch(*(t.to(device) for t in (self.x, self.lengths, self.labels, self.index)))

    def __len__(self) -> int:
        return self.x.shape[0]


def pad_series(series: list[np.ndarray] | list[Tensor]) -> tuple[Tensor, Tensor]:
    """Right-zero-pad a list of (T_i, C) arrays -> x (B, max T_i, C), lengths (B,)."""
    lengths = torch.tensor([s.shape[0] for s in series], dtype=torch.int64)
    x = torch.zeros(len(series), int(lengths.max()), series[0].shape[1], dtype=torch.float32)
    for i, s in enumerate(series):
        x[i, : s.shape[0]] = torch.as_tensor(s)
    return x, lengths
