# @package _global_
# DTW-1NN's search space: the Sakoe-Chiba band (a fraction of the length; 1.0 = full DTW).
# A predictor only classifies: its objective is classify/acc.
defaults:
  - common
  - override /model: dtw_knn
  - _self_

hparams:
  method: dtw_knn
  objective: classify/acc

hydra:
  sweeper:
    params:
      model.featurizer.window: choice(0.05, 0.1, 0.2, 0.5, 1.0)
      model.featurizer.engine: aeon                # the numba engine is full DTW only (no band)
      trainer.max_steps: null                      # no training: no training budget
