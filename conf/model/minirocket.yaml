# Reference row: aeon's MiniRocket features (Dempster et al. 2021), no training steps.
# aeon 1.6 has no variable-length MiniRocket: unequal lengths are padded (or resampled) to the
# longest train length, see src/models/featurizers.py.
name: minirocket
kind: featurizer       # fitted in one pass, transform() gives representations
# Clusterability on the first 100 principal components (the paper's L): a full-covariance GMM
# on hundreds or thousands of raw features is infeasible. Anomaly and SVM use every feature.
cluster_dim: 100
featurizer:
  _target_: src.models.featurizers.MiniRocketFeatures
  n_kernels: 10000               # rounded down to a multiple of 84 -> 9996 features
  max_dilations_per_kernel: 32
  unequal_length: pad            # pad | resample
  seed: ${seed}
  n_jobs: 1
