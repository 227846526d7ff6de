# @package _global_
# Tables 3, 6, 7 "TS-Rep (L = 100)": TS-Rep as configured (L = 100, the dataset's batch size).
defaults:
  - override /model: tsrep
