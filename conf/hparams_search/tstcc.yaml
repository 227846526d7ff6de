# @package _global_
# TS-TCC's search space: learning rate, NT-Xent temperature, the loss weights lambda1 / lambda2,
# the strong augmentation (jitter, segments), batch size, L (the CNN's width), its kernel
# and dropout, and the training steps (common.yaml's capped choice).
defaults:
  - common
  - override /model: tstcc
  - _self_

hparams:
  method: tstcc

hydra:
  sweeper:
    params:
      model.optimizer.lr: tag(log, interval(1e-4, 1e-2))
      model.loss.temperature: interval(0.05, 0.5)
      model.loss.tc_weight: interval(0.1, 2.0)
      model.loss.cc_weight: interval(0.1, 2.0)
      model.sampler.jitter_sigma: interval(0.1, 2.0)
      model.sampler.max_segments: choice(2, 4, 8, 12)
      dataset.batch_size: choice(8, 16, 32, 64)
      model.encoder.out_dim: choice(50, 100, 200)
      model.encoder.kernel_size: choice(4, 8, 16)  # the 3-block CNN's kernel (out_dim: its width)
      model.encoder.dropout: interval(0.1, 0.5)
