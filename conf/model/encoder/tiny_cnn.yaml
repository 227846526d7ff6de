# The smallest causal CNN, for tests and first looks (`model/encoder=tiny_cnn`; with
# `debug=tiny`): one block of 4 channels, L = 4.
defaults:
  - causal_cnn
  - _self_

channels: 4
depth: 1
reduced_size: 4
out_dim: 4
