# @package _global_
# TS-Rep's search space: learning rate, crop range (fractions of the series' length), the
# NN-positive probability p and its warm-up (in steps), batch size, representation size L, the causal
# CNN's depth and width, and the training steps (common.yaml's capped choice).
#   python -m src.train -m hparams_search=tsrep dataset=<name>
defaults:
  - common
  - override /model: tsrep
  - _self_

hparams:
  method: tsrep

hydra:
  sweeper:
    params:
      model.optimizer.lr: tag(log, interval(1e-4, 1e-2))
      model.sampler.min_frac: interval(0.1, 0.5)
      model.sampler.max_frac: interval(0.5, 0.9)
      model.bank.p: interval(0.0, 1.0)
      # the NN positive's warm-up in steps, each below the smallest steps choice (250), so
      # every trial uses it (warm-up in epochs, 0-100, left most short trials without it)
      model.bank.warmup_steps: choice(0, 50, 100, 200)
      dataset.batch_size: choice(8, 16, 32, 64)
      model.encoder.out_dim: choice(50, 100, 200)
      model.encoder.depth: choice(4, 6, 10)        # causal CNN blocks
      model.encoder.channels: choice(20, 40, 80)   # their width
