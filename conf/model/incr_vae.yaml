# Incr-VAE (Azzalini et al., RA-L 2021; no public code): a VAE over whole series, the posterior
# mean as the representation. Architecture chosen (docs/baselines.md): bidirectional GRU
# encoder over the valid steps, GRU decoder fed z at every step, unit-variance Gaussian
# likelihood over the valid steps; loss = reconstruction + beta KL (the negative ELBO).
# Trains on the batches as they are (no view sampler); L = 100 for the paper comparison.
defaults:
  - encoder: gru_vae
  - _self_

name: incr_vae
kind: learned          # trained by Lightning (src.models.kinds)

loss:
  _target_: src.losses.vae.vae_loss
  _partial_: true
  beta: 1.0              # KL weight (1: the plain ELBO)

optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  foreach: true          # multi-tensor Adam: the for-loop one's values bit for bit, faster (docs/performance.md)
  lr: 1.0e-3
  betas: [0.9, 0.999]

system:
  _target_: src.systems.vae.VAESystem
  _partial_: true        # src.run.build.build_system adds encoder, loss, optimizer
  seed: ${seed}
  decoder:
    _target_: src.models.vae.GRUDecoder
    _partial_: true      # the system adds out_channels and latent_dim from the encoder
    hidden_size: ${model.encoder.hidden_size}
    num_layers: ${model.encoder.num_layers}
