# @package _global_
# Table 8 "TS-Rep (fixed length)": TS-Rep on series of one length, the paper's pre-processing.
# - manipulation, wmr: the published fixed-length files (dataset.variant=fixed: Manipulation
#   resampled to 640 steps, WMR zero-padded to 440).
# - every other dataset: dataset.length=pad, each series right-padded to the longest series of
#   the dataset (train and test) with zeros after standardisation (the train mean), the padded
#   steps counted as data, as in the paper's zero-padded WMR and QCAT files;
#   dataset.length=resample instead interpolates linearly to that length (the paper's
#   Manipulation). A dataset whose series already share one length (basicmotions, uci_robot,
#   qcat, qcat6, putany, borealtc windows) is unchanged: this row is then TS-Rep as it is.
dataset:
  variant: fixed
  length: pad
