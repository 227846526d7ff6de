# TS-Rep ablation "w/o batch negatives" (paper Table 8): K negatives per anchor from random
# train series (T-Loss's), instead of the other series of the batch.
#   model=tsrep model/sampler=tsrep_train_negatives
defaults:
  - tsrep
  - _self_

negatives: train
n_negatives: 10          # K, the reference's nb_random_samples
