# TS2Vec: two overlapping random crops per series (within its own length) + timestamp masks.
_target_: src.sampling.crops.TS2VecCropSampler
keep_prob: 0.5           # each latent step kept with this probability (the reference's binomial mask)
