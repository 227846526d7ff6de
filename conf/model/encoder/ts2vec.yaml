# TS2Vec's dilated CNN (Yue et al. 2022 defaults); out_dim (L) 100 for the paper comparison,
# the reference's is 320. in_channels comes from the data.
_target_: src.models.ts2vec.TS2VecEncoder
_partial_: true
hidden_dim: 64
depth: 10
out_dim: 100
kernel_size: 3
dropout: 0.1
