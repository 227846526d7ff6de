"""The VAE's negative ELBO, a pure function of the series, its reconstruction and the posterior."""

from __future__ import annotations

import torch
from torch import Tensor


def reconstruction_error(x: Tensor, x_hat: Tensor, lengths: Tensor) -> Tensor:
    """Per-series 0.5 * sum of squared errors over the valid steps and all channels:
    x, x_hat (B, T, C), lengths (B,) -> (B,) (-log N(x; x_hat, I) up to a constant)."""
    valid = torch.arange(x.shape[1], device=x.device)[None, :] < lengths[:, None]
    return 0.5 * ((x - x_hat) ** 2 * valid[..., None].to(x.dtype)).sum((1, 2))


def kl_divergence(mean: Tensor, log_var: Tensor) -> Tensor:
    """KL(N(mean, exp(log_var)) || N(0, I)) per series: (B, L) -> (B,)."""
    return 0.5 * (mean ** 2 + log_var.exp() - 1.0 - log_var).sum(-1)


def vae_loss(x: Tensor, x_hat: Tensor, lengths: Tensor, mean: Tensor, log_var: Tensor,
             beta: float) -> Tensor:
    """Negative ELBO averaged over the batch: mean_i [reconstruction_i + beta KL_i]."""
    return (reconstruction_error(x, x_hat, lengths) + beta * kl_divergence(mean, log_var)).mean()
