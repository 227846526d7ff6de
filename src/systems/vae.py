"""The VAE system (Incr-VAE): whole series in, reparameterised latent, reconstruction out."""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor, nn

from src.data.batch import SeriesBatch
from src.losses.vae import kl_divergence, reconstruction_error
from src.systems.base import RepresentationSystem
from src.systems.finite_loss import require_finite


class VAESystem(RepresentationSystem):
    """Trains `encoder` (with posterior(x, lengths) -> mean, log_var) and a decoder built as
    decoder(out_channels=encoder.in_channels, latent_dim=encoder.out_dim) on SeriesBatches
    with loss(x, x_hat, lengths, mean, log_var). The representation is the posterior mean.
    seed seeds the reparameterisation noise.
    """

    def __init__(self, encoder: nn.Module, loss: Callable[..., Tensor],
                 optimizer: Callable[..., torch.optim.Optimizer], seed: int,
                 decoder: Callable[..., nn.Module]):
        super().__init__(encoder, loss, optimizer)
        self.decoder = decoder(out_channels=encoder.in_channels, latent_dim=encoder.out_dim)
        self.noise_generator = torch.Generator().manual_seed(seed + 2)

    def reconstruct(self, batch: SeriesBatch, sample: bool) -> tuple[Tensor, Tensor, Tensor]:
        """x_hat (B, T, C) from z ~ q(z | x) (sample) or z = mean, with the mean and log_var."""
        mean, log_var = self.encoder.posterior(batch.x, batch.lengths)
        z = mean
        if sample:
            eps = torch.randn(mean.shape, generator=self.noise_generator).to(mean.device)
            z = mean + torch.exp(0.5 * log_var) * eps
        return self.decoder(z, batch.lengths, batch.x.shape[1]), mean, log_var

    def training_step(self, batch: SeriesBatch, batch_idx: int) -> Tensor:
        x_hat, mean, log_var = self.reconstruct(batch, sample=True)
        loss = self.loss(batch.x, x_hat, batch.lengths, mean, log_var)
        require_finite(loss, self)
        b = len(batch)
        self.log("train/loss", loss, prog_bar=True, batch_size=b)
        with torch.no_grad():
            self.log("train/recon", reconstruction_error(batch.x, x_hat, batch.lengths).mean(),
                     batch_size=b)
            self.log("train/kl", kl_divergence(mean, log_var).mean(), batch_size=b)
        return loss

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint["noise_generator"] = self.noise_generator.get_state()

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        if "noise_generator" in checkpoint:
            self.noise_generator.set_state(checkpoint["noise_generator"])
