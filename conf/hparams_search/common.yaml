# @package _global_
# What every search shares (each conf/hparams_search/<method>.yaml starts from it): the
# project's Optuna sweeper (src.experiments.optuna_sweeper: ask/tell on a persistent study,
# TPE seeded by `seed`, a median pruner), the same trial budget and the same most training
# steps per trial for every method, the validation split the objective is scored on, one
# folder per trial and src.experiments.search's callback (best_overrides.txt,
# best_config.yaml, the optional final retrain).
#   python -m src.train -m hparams_search=<method> dataset=<name> [hydra.sweeper.n_trials=N]
# The same command again continues the study in <sweep dir>/optuna.db (a killed search keeps
# its finished trials); several processes running it share the trials.
defaults:
  - override /hydra/sweeper: null

hparams:
  search: true
  method: null           # the model this search space is for (set by each method's file)
  max_steps: 2000        # the most training steps of a trial: caps trainer.max_steps' choice
  report_every_n_steps: 100  # the pruning callback scores the objective this often
  pruner:                # null: no pruning (values are still reported)
    _target_: optuna.pruners.MedianPruner
    n_startup_trials: 4  # no pruning before 4 trials have finished (their medians are the bar)
    n_warmup_steps: 200  # nor before step 200 of a trial (early NMI says little)
    interval_steps: 1    # every report after the warm-up is checked

dataset:
  val_fraction: 0.2      # of each class of train; the test set is never read

eval:
  after_train: true      # the objective is a downstream score on the validation split
  plots: false           # no figures per trial (the final retrain draws them)

callbacks:
  pruning:               # a no-op outside a trial (src.callbacks.pruning)
    _target_: src.callbacks.pruning.OptunaPruning
    objective: ${hparams.objective}
    every_n_steps: ${hparams.report_every_n_steps}
    seed: ${seed}
    storage: ${hparams.storage}
    study: ${hparams.study}
    trial: ${hparams.trial}
    pruner: ${hparams.pruner}

hydra:
  sweep:
    # no timestamp: the same command finds its study again (another folder: another study)
    dir: ${paths.root}/search/${dataset.name}/${model.name}
    subdir: trial${hparams.trial}   # the Optuna trial number
  sweeper:
    _target_: hydra_plugins.tsrep_optuna_sweeper.TSRepOptunaSweeper
    direction: ${hparams.direction}
    n_trials: 20         # the budget: the same for every method (finished trials, all workers)
    n_jobs: 1            # trials asked together per round (>1 with hydra/launcher=joblib)
    max_steps: ${hparams.max_steps}
    storage: ${hparams.storage}   # null: sqlite:///<sweep dir>/optuna.db
    study_name: null     # null: the sweep folder relative to paths.root
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: ${seed}
    pruner: ${hparams.pruner}
    params:
      # the training budget, the same choice for every learned method (values above
      # hparams.max_steps become it); the featurizers' files drop it (null)
      trainer.max_steps: choice(250, 500, 1000, 2000)
  callbacks:
    search:
      _target_: src.experiments.search.SearchCallback
