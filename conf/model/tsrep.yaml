# TS-Rep (paper Table 9): causal dilated CNN, adjacent anchor/positive, batch negatives,
# triplet loss (Eq. 1), nearest-neighbour positive from a bank of train representations.
defaults:
  - encoder: causal_cnn
  - sampler: tsrep
  - _self_

name: tsrep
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

bank:
  enabled: true          # false = the "w/o NN" ablation
  # online (default: the reference, and the best-scoring of the three in docs/fidelity.md):
  # positive-crop representations written batch by batch | epoch: the train set re-encoded
  # at each epoch end (the paper's wording) | previous_epoch: the crops written during an
  # epoch become the bank at its end
  mode: online
  p: 0.6                 # Bernoulli probability of using the nearest neighbour
  per_sample: false      # false: one draw per batch (reference); true: one per sample
  warmup_epochs: 30
  warmup: paper          # paper: NN from epoch index 30 (after 30 full epochs) | reference: from 29 (its epochs+1 >= 30)
  # For data too large for epochs (an epoch of N / batch_size steps longer than max_steps):
  warmup_steps: null     # an int: the NN positive from this global step on (replaces warmup_epochs)
  refresh_every_n_steps: null  # epoch / previous_epoch banks: refresh every n steps, not at epoch ends
  chunk_size: 65536      # bank rows per distance block (bounds search memory)
  search: faiss          # exact L1 search: faiss (CPU, 2-3x faster) | torch (cdist in chunks)

system:
  _target_: src.systems.triplet.TripletSystem
  _partial_: true        # src.run.build.build_system adds encoder, loss, optimizer, n_train
  seed: ${seed}
  nn_enabled: ${model.bank.enabled}
  nn_p: ${model.bank.p}
  nn_per_sample: ${model.bank.per_sample}
  nn_warmup_epochs: ${model.bank.warmup_epochs}
  nn_warmup_rule: ${model.bank.warmup}
  nn_warmup_steps: ${model.bank.warmup_steps}
  bank_mode: ${model.bank.mode}
  bank_chunk_size: ${model.bank.chunk_size}
  bank_search: ${model.bank.search}
  gather_negatives: false  # DDP: true = batch negatives from every rank (with gradients)
  length_buckets: 4      # encode the views in <= 4 groups of similar length (exact, faster)
