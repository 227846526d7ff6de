# @package _global_
# MiniRocket's search space (fitted in one pass: a trial costs no training): kernels and
# dilations per kernel (no training steps to choose).
defaults:
  - common
  - override /model: minirocket
  - _self_

hparams:
  method: minirocket

hydra:
  sweeper:
    params:
      model.featurizer.n_kernels: choice(840, 2520, 5040, 9996)
      model.featurizer.max_dilations_per_kernel: choice(8, 16, 32, 64)
      trainer.max_steps: null                      # fitted in one pass: no training budget
