# Entry point of `python -m src.train`. Groups: dataset, model (with encoder/sampler
# sub-groups), trainer, callbacks, logger, paths, hydra, experiment.
defaults:
  - dataset: basicmotions
  - model: tsrep
  - trainer: default
  - callbacks: default
  - logger: tensorboard
  - paths: default
  - hydra: default
  - _self_
  - experiment: null

seed: 0
# torch intra-op threads; null keeps torch's default (one per physical core).
threads: null

eval:
  after_train: true   # run src.evaluate's downstream tasks at the end of training
