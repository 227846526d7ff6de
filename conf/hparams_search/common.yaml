# @package _global_
# What every search shares (each conf/hparams_search/<method>.yaml starts from it): Hydra's
# Optuna sweeper (TPE, seeded by `seed`), the same trial budget for every method, the
# validation split the objective is scored on, one folder per trial and src.experiments.search's
# callback (best_overrides.txt, best_config.yaml, the optional final retrain).
#   python -m src.train -m hparams_search=<method> dataset=<name> [hydra.sweeper.n_trials=N]
defaults:
  - override /hydra/sweeper: optuna

hparams:
  search: true
  method: null           # the model this search space is for (set by each method's file)

dataset:
  val_fraction: 0.2      # of each class of train; the test set is never read

eval:
  after_train: true      # the objective is a downstream score on the validation split
  plots: false           # no figures per trial (the final retrain draws them)

hydra:
  sweep:
    dir: ${paths.root}/search/${dataset.name}/${model.name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: trial${hydra.job.num}
  sweeper:
    direction: ${hparams.direction}
    n_trials: 20         # the budget: the same for every method
    n_jobs: 1            # trials asked one at a time: each sees every earlier result
    sampler:
      seed: ${seed}
  callbacks:
    search:
      _target_: src.experiments.search.SearchCallback
