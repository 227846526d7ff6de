# @package _global_
# The GRU VAE's search space: learning rate, KL weight beta, GRU width and depth, batch
# size, L, and the training steps (common.yaml's capped choice).
defaults:
  - common
  - override /model: incr_vae
  - _self_

hparams:
  method: incr_vae

hydra:
  sweeper:
    params:
      model.optimizer.lr: tag(log, interval(1e-4, 1e-2))
      model.loss.beta: tag(log, interval(0.01, 10.0))
      model.encoder.hidden_size: choice(32, 64, 128, 256)
      dataset.batch_size: choice(8, 16, 32, 64)
      model.encoder.out_dim: choice(50, 100, 200)
      model.encoder.num_layers: choice(1, 2)       # GRU depth (hidden_size: its width)
