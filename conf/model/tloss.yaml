# T-Loss (Franceschi et al. 2019; REFERENCE.md §3): TS-Rep's causal CNN, a positive window
# inside a random anchor, K negatives per anchor from random train series, triplet loss
# -log s(a.p) - (1/K) sum_k log s(-a.n_k) (negative_penalty 1). No nearest-neighbour positive.
# Paper comparison (Appendix H): L = 100, the dataset's batch size and trainer.max_steps.
# The reference's own defaults:
#   model=tloss model.encoder.out_dim=320 dataset.batch_size=10 trainer.max_steps=1500
defaults:
  - encoder: causal_cnn_tloss
  - sampler: tloss
  - _self_

name: tloss
kind: learned          # trained by Lightning (src.models.kinds)

loss:
  _target_: src.losses.triplet.triplet_loss
  _partial_: true

optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  foreach: true          # multi-tensor Adam: the for-loop one's values bit for bit, faster (docs/performance.md)
  lr: 1.0e-3
  betas: [0.9, 0.999]

system:
  _target_: src.systems.triplet.TripletSystem
  _partial_: true        # src.run.build.build_system adds encoder, loss, optimizer, n_train
  seed: ${seed}
  nn_enabled: false      # T-Loss has no nearest-neighbour positive (the bank stays unused)
  nn_p: 0.0
  nn_per_sample: false
  nn_warmup_epochs: 0
  nn_warmup_rule: paper
  bank_mode: epoch
  bank_chunk_size: 65536
  bank_search: torch     # unused (no NN positive)
  length_buckets: 4      # encode the views in <= 4 groups of similar length (exact, faster)
