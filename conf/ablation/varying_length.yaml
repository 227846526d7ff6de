# @package _global_
# Table 8 "TS-Rep (varying length)": the native lengths, no padding or resampling; every
# pooling and crop honours the lengths (manipulation, wmr: dataset.variant=varying, the
# NaN-padded files with the padding removed). Equal-length datasets give the fixed-length row.
dataset:
  variant: varying
  length: native
