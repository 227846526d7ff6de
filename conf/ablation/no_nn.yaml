# @package _global_
# Table 8 "W/o NN": no nearest-neighbour positive (the bank is never used); fixed length.
defaults:
  - fixed_length
  - _self_

model:
  bank:
    enabled: false
