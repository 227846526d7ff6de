# @package _global_
# Table 8 "W/o batch negatives": K = 10 negatives per anchor from random train series (T-Loss's)
# instead of the other series of the batch; fixed length.
defaults:
  - fixed_length
  - override /model/sampler: tsrep_train_negatives
  - _self_
