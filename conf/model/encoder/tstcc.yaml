# TS-TCC's 3-block CNN (HAR defaults: kernel 8, stride 1, dropout 0.35); out_dim (L) is the last
# block's channels: 100 for the paper comparison, the reference's is 128. in_channels from the data.
_target_: src.models.tstcc.TSTCCEncoder
_partial_: true
out_dim: 100
kernel_size: 8
stride: 1
dropout: 0.35
