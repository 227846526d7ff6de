# @package _global_
# T-Loss's search space: learning rate, negatives per anchor K, batch size, L, the causal
# CNN's depth and width, and the training steps (common.yaml's capped choice).
defaults:
  - common
  - override /model: tloss
  - _self_

hparams:
  method: tloss

hydra:
  sweeper:
    params:
      model.optimizer.lr: tag(log, interval(1e-4, 1e-2))
      model.sampler.n_negatives: choice(1, 2, 5, 10, 20)
      dataset.batch_size: choice(8, 16, 32, 64)
      model.encoder.out_dim: choice(50, 100, 200)
      model.encoder.depth: choice(4, 6, 10)        # causal CNN blocks
      model.encoder.channels: choice(20, 40, 80)   # their width
