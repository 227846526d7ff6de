# T-Loss: positive inside a random anchor, K negatives per anchor from the train set.
_target_: src.sampling.tloss.TLossSampler
n_negatives: 10          # K (the reference's nb_random_samples)
