"""Incr-VAE's variational autoencoder over whole series (after Azzalini et al., RA-L 2021,
which has no public code; the architecture chosen is written down in docs/baselines.md).

Encoder q(z | x): a bidirectional GRU over each series' valid steps (packed, so the padding is
never read), its last layer's final states in both directions -> Linear -> posterior mean and
log-variance; the representation is the posterior mean. Decoder p(x | z): a GRU fed z at every
step, its initial state tanh(Linear(z)), -> Linear to the channels: the mean of a unit-variance
Gaussian per step and channel, over each series' own length.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence


def _pack(x: Tensor, lengths: Tensor):
    return pack_padded_sequence(x, lengths.cpu(), batch_first=True, enforce_sorted=False)


class GRUVAEEncoder(nn.Module):
    """forward: x (B, T, C) right-zero-padded, lengths (B,) -> posterior mean (B, out_dim)."""

    def __init__(self, in_channels: int, hidden_size: int, num_layers: int, out_dim: int,
                 bidirectional: bool):
        super().__init__()
        self.gru = nn.GRU(in_channels, hidden_size, num_layers, batch_first=True,
                          bidirectional=bidirectional)
        self.directions = 2 if bidirectional else 1
        self.mean = nn.Linear(self.directions * hidden_size, out_dim)
        self.log_var = nn.Linear(self.directions * hidden_size, out_dim)
        self.in_channels = in_channels
        self.out_dim = out_dim

    def posterior(self, x: Tensor, lengths: Tensor) -> tuple[Tensor, Tensor]:
        """Mean and log-variance of q(z | x): two (B, out_dim)."""
        if x.ndim != 3 or x.shape[-1] != self.in_channels:
            raise ValueError(
                f"encoder expects input (B, T, {self.in_channels}); got {tuple(x.shape)}")
        _, h = self.gru(_pack(x, lengths))  # (layers * directions, B, H)
        h = h[-self.directions:].transpose(0, 1).reshape(x.shape[0], -1)  # last layer
        return self.mean(h), self.log_var(h)

    def forward(self, x: Tensor, lengths: Tensor) -> Tensor:
        return self.posterior(x, lengths)[0]


class GRUDecoder(nn.Module):
    """forward: z (B, latent_dim), lengths (B,), T -> reconstruction (B, T, out_channels),
    zero past each length."""

    def __init__(self, out_channels: int, latent_dim: int, hidden_size: int, num_layers: int):
        super().__init__()
        self.init = nn.Linear(latent_dim, num_layers * hidden_size)
        self.gru = nn.GRU(latent_dim, hidden_size, num_layers, batch_first=True)
        self.out = nn.Linear(hidden_size, out_channels)
        self.num_layers = num_layers
        self.hidden_size = hidden_size

    def forward(self, z: Tensor, lengths: Tensor, t: int) -> Tensor:
        h0 = torch.tanh(self.init(z)).reshape(-1, self.num_layers, self.hidden_size)
        inputs = z[:, None, :].expand(-1, t, -1)
        out, _ = self.gru(_pack(inputs, lengths), h0.transpose(0, 1).contiguous())
        out, _ = pad_packed_sequence(out, batch_first=True, total_length=t)  # zero past lengths
        valid = torch.arange(t, device=z.device)[None, :] < lengths[:, None]
        return self.out(out) * valid[..., None].to(out.dtype)
