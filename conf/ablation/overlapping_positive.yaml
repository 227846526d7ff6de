# @package _global_
# Table 8 "W/o non-overlapping subseries": T-Loss's overlapping positive (a window inside a
# random anchor, l_pos ~ U{1, m}) instead of the adjacent, non-overlapping one; fixed length.
defaults:
  - fixed_length
  - override /model/sampler: tsrep_inside_positive
  - _self_
