# A small causal CNN for tests that need a few layers of context (`model/encoder=small_cnn`):
# three blocks of 8 channels, L = 4 (tests/conftest.py's trained run, the bad-input table).
defaults:
  - causal_cnn
  - _self_

channels: 8
depth: 3
reduced_size: 8
out_dim: 4
