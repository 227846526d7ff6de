"""What the rest of the package may ask of an encoder (every encoder of src.models)."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from torch import Tensor


@runtime_checkable
class Encoder(Protocol):
    """Instance representations of right-zero-padded batches.

    in_channels: C; out_dim: L; forward(x (B, T, C), lengths (B,)) -> (B, L), independent of
    the padding."""

    in_channels: int
    out_dim: int

    def forward(self, x: Tensor, lengths: Tensor) -> Tensor: ...


@runtime_checkable
class PerStepEncoder(Encoder, Protocol):
    """An encoder with per-step output: per_timestep(x (B, T, C), lengths (B,)) -> (B, T, L)
    (values after a series' end are meaningless; TS-Rep's causal step t represents the series
    cut at t)."""

    def per_timestep(self, x: Tensor, lengths: Tensor) -> Tensor: ...
