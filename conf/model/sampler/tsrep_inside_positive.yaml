# TS-Rep ablation "w/o non-overlapping subseries" (paper Table 8): the reference's overlapping
# sampling (T-Loss's): l_pos ~ U{1, m}, the positive a window inside a random anchor.
#   model=tsrep model/sampler=tsrep_inside_positive
defaults:
  - tsrep
  - _self_

positive: inside
