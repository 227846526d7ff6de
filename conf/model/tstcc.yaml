# TS-TCC (Eldele et al. 2021; REFERENCE.md §3), the HAR defaults: 3-block CNN, weak (scaling)
# and strong (segment permutation + jitter) views drawn for every batch, temporal contrasting
# (transformer context predicts the other view's next features, both directions) and
# contextual contrasting (NT-Xent of the projected contexts). Loss = TC1 + TC2 + 0.7 CC.
# Representation: max of the last block's features over valid steps.
# Paper comparison (Appendix H): L = 100 (final_out_channels), the dataset's batch size and
# trainer.max_steps. The reference's own (HAR) defaults:
#   model=tstcc model.encoder.out_dim=128 dataset.batch_size=128 trainer.max_steps=-1 trainer.max_epochs=40
defaults:
  - encoder: tstcc
  - sampler: tstcc
  - _self_

name: tstcc
kind: learned          # trained by Lightning (src.models.kinds)

loss:
  _target_: src.losses.tstcc.tstcc_loss
  _partial_: true
  temperature: 0.2       # NT-Xent, cosine similarity
  tc_weight: 1.0         # lambda1
  cc_weight: 0.7         # lambda2

optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  foreach: true          # multi-tensor Adam: the for-loop one's values bit for bit, faster (docs/performance.md)
  lr: 3.0e-4
  betas: [0.9, 0.99]
  weight_decay: 3.0e-4

system:
  _target_: src.systems.tstcc.TSTCCSystem
  _partial_: true        # src.run.build.build_system adds encoder, loss, optimizer
  seed: ${seed}
  temporal_contrast:
    _target_: src.models.tstcc.TemporalContrast
    _partial_: true      # the system adds channels = encoder.out_dim
    hidden_dim: 100
    timesteps: 6         # prediction horizons (fewer when the shortest series has fewer features)
    depth: 4
    heads: 4
    mlp_dim: 64
    dropout: 0.1
