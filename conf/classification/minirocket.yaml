# @package _global_
# Table 6 "ROCKET": the MiniRocket reference row (conf/model/minirocket.yaml), seeded kernels.
defaults:
  - override /model: minirocket
