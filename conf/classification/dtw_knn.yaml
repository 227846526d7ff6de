# @package _global_
# Table 6 "DTW-KNN": 1-nearest-neighbour under DTW (conf/model/dtw_knn.yaml). Deterministic:
# every seed gives the same numbers (std 0); on a large dataset sweep it with one seed.
defaults:
  - override /model: dtw_knn
