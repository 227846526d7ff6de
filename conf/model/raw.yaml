# Reference row without representation learning: the (standardised) raw values, flattened;
# resampled by linear interpolation to the longest train length when lengths vary.
# No training steps: train.py fits the featurizer and scores it like any representation.
name: raw
kind: featurizer       # fitted in one pass, transform() gives representations
# Clusterability on the first 100 principal components (the paper's L): a full-covariance GMM
# on hundreds or thousands of raw features is infeasible. Anomaly and SVM use every feature.
cluster_dim: 100
featurizer:
  _target_: src.models.featurizers.RawFeatures
