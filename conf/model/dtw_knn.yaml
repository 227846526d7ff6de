# Reference row: 1-nearest-neighbour under DTW, on unequal lengths as they are.
# Classification only (classify/acc, classify/cv10_acc); deterministic, no training steps.
name: dtw_knn
kind: predictor        # fitted in one pass, predict() gives labels: classification only
featurizer:
  _target_: src.models.featurizers.DTWKNN
  window: null                   # Sakoe-Chiba band as a fraction of the length; null = full DTW
  engine: numba                  # numba: exact pruned full-DTW search (src/models/dtw.py, 15x faster on BorealTC, same neighbour); aeon: aeon's classifier (needed for a window)
  n_jobs: 1
