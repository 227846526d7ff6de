# @package _global_
# TS2Vec's search space: learning rate, instance/temporal weight alpha, the timestamp mask's
# keep probability, hidden width and depth, batch size, L, and the training steps
# (common.yaml's capped choice).
defaults:
  - common
  - override /model: ts2vec
  - _self_

hparams:
  method: ts2vec

hydra:
  sweeper:
    params:
      model.optimizer.lr: tag(log, interval(1e-4, 1e-2))
      model.loss.alpha: interval(0.0, 1.0)
      model.sampler.keep_prob: interval(0.3, 0.9)
      model.encoder.hidden_dim: choice(32, 64, 128)
      dataset.batch_size: choice(8, 16, 32, 64)
      model.encoder.out_dim: choice(50, 100, 200)
      model.encoder.depth: choice(4, 6, 10)        # dilated conv blocks (hidden_dim: their width)
