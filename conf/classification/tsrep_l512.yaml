# @package _global_
# Tables 6, 7 "TS-Rep (L = 512)": the paper's comparison with IAE, L = 512 and B = 64 (paper
# Appendix H), with the CNN's reduced size 160 as the reference runs it
# (scripts/putany.sh: OUT_CHANNELS=512, BATCH_SIZE=64, CNN_OUTPUT_SIZE=160 for this row).
defaults:
  - override /model: tsrep
  - _self_

model:
  encoder:
    out_dim: 512
    reduced_size: 160
dataset:
  batch_size: 64
