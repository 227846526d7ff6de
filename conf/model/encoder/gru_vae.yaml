# Incr-VAE's encoder q(z | x): bidirectional GRU over the valid steps -> posterior mean (the
# representation, out_dim = L = 100) and log-variance. in_channels comes from the data.
_target_: src.models.vae.GRUVAEEncoder
_partial_: true
hidden_size: 128
num_layers: 1
bidirectional: true
out_dim: 100
