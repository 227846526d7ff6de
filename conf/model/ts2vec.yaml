# TS2Vec (Yue et al. 2022; REFERENCE.md §3): dilated CNN with per-step outputs, two overlapping
# random crops with timestamp masks, hierarchical instance + temporal contrast of the common
# segment; encoding with the running average of the weights, max pool over valid steps.
# Paper comparison (Appendix H): L = 100, the dataset's batch size and trainer.max_steps.
# The reference's own defaults (200 iterations when N*T*C <= 100000, else 600):
#   model=ts2vec model.encoder.out_dim=320 dataset.batch_size=8 trainer.max_steps=200
defaults:
  - encoder: ts2vec
  - sampler: ts2vec
  - _self_

name: ts2vec
kind: learned          # trained by Lightning (src.models.kinds)

loss:
  _target_: src.losses.ts2vec.hierarchical_contrastive_loss
  _partial_: true
  alpha: 0.5             # instance vs temporal contrast weight
  temporal_unit: 0       # temporal contrast from the first scale on

optimizer:
  _target_: torch.optim.AdamW
  _partial_: true
  foreach: true          # multi-tensor Adam: the for-loop one's values bit for bit, faster (docs/performance.md)
  lr: 1.0e-3
  weight_decay: 0.01     # torch's AdamW default, as the reference

system:
  _target_: src.systems.ts2vec.TS2VecSystem
  _partial_: true        # src.run.build.build_system adds encoder, loss, optimizer
  average_weights: true  # the reference encodes with swa_utils.AveragedModel of the weights
