# @package _global_
# Tables 6, 7 "TS-Rep (L = 512)": the paper's comparison with IAE, L = 512 and B = 64.
defaults:
  - override /model: tsrep
  - _self_

model:
  encoder:
    out_dim: 512
dataset:
  batch_size: 64
