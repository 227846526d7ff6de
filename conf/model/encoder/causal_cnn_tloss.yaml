# T-Loss's causal CNN (Franceschi et al. 2019 defaults): TS-Rep's encoder with reduced_size 160.
# out_dim (L) stays 100 for the paper comparison; the reference's L is 320.
defaults:
  - causal_cnn
  - _self_

reduced_size: 160
