# @package _global_
# A run small enough for a test or a first look at a new setup: `debug=tiny` (with
# `model/encoder=tiny_cnn` for a causal-CNN method, the smallest encoder). One thread, no
# progress bar, clusterability only at the end, 2 steps, SVM fits capped at 1000
# iterations. tests/ use it as their one shared small configuration.
trainer:
  max_steps: 2
threads: 1
callbacks:
  progress: null
  clusterability:
    every_n_epochs: 0
eval:
  svm_max_iter: 1000
