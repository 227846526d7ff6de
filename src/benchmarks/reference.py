"""The reference implementation's formulation of the causal CNN, for exactness checks and
the benchmark baseline: float64, symmetric padding then chopping, no 1x1 collapse, one
unpadded series at a time. Same weights as a CausalCNNEncoder."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from src.models.encoder import CausalBlock, CausalCNNEncoder, CausalConv1d


def _conv(conv: CausalConv1d, x: Tensor) -> Tensor:
    reach = (conv.kernel_size - 1) * conv.dilation
    w, b = conv.conv.weight.to(x.dtype), conv.conv.bias.to(x.dtype)
    out = F.conv1d(x, w, b, padding=reach, dilation=conv.dilation)  # symmetric padding
    return out[..., :-reach] if reach else out  # chop the last `reach` steps


def _block(block: CausalBlock, x: Tensor) -> Tensor:
    h = F.leaky_relu(_conv(block.conv1, x), block.negative_slope)
    h = F.leaky_relu(_conv(block.conv2, h), block.negative_slope)
    if isinstance(block.residual, torch.nn.Conv1d):
        res = F.conv1d(x, block.residual.weight.to(x.dtype), block.residual.bias.to(x.dtype))
    else:
        res = x
    return h + res


def reference_features(encoder: CausalCNNEncoder, x: Tensor, dtype: torch.dtype = torch.float64
                       ) -> Tensor:
    """Per-step features of unpadded series x (B, T, C) -> (B, reduced_size, T)."""
    h = x.transpose(1, 2).to(dtype)
    for block in encoder.network:
        h = _block(block, h)
    return h


def reference_forward(encoder: CausalCNNEncoder, x: Tensor, dtype: torch.dtype = torch.float64
                      ) -> Tensor:
    """Representation of equal-length unpadded series x (B, T, C) -> (B, L), max over all steps."""
    h = reference_features(encoder, x, dtype).amax(dim=-1)
    return F.linear(h, encoder.linear.weight.to(dtype), encoder.linear.bias.to(dtype))


def reference_encode_each(encoder: CausalCNNEncoder, series: list[Tensor],
                          dtype: torch.dtype = torch.float64) -> Tensor:
    """Representations of series of different lengths, one at a time (the reference's loop):
    list of (T_i, C) -> (N, L)."""
    return torch.cat([reference_forward(encoder, s[None], dtype) for s in series])
