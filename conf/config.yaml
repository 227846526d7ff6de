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
  - hparams_search: null  # hparams_search=<method>: Optuna search (conf/hparams_search/)
  - debug: null           # debug=tiny: the smallest run (conf/debug/tiny.yaml), for tests

seed: 0
# torch intra-op threads; null: the cores not used by other processes when training starts
# (at most torch's default, one per physical core; a resume keeps the run's first count):
# src/machine/threads.py, docs/performance.md "Threads on a busy machine".
threads: null

# A validation split carved from train (src/data/val_split.py): the fraction of each class
# moved to the evaluation set, which replaces the test set (so the test set is never read).
# null: no split. Set by the searches (conf/hparams_search/); val_seed fixes the split.
dataset:
  val_fraction: null
  val_seed: 0

# Hyperparameter search (src/experiments/search.py; docs/experiments.md): hparams_search=<method> sets
# search=true; the objective is a metrics.json key scored on the validation split.
hparams:
  search: false
  objective: cluster_test/nmi  # or classify/acc, anomaly/auroc, cluster_test/dbi (minimize) ...
  direction: maximize          # maximize | minimize (checked against the metric)
  final: false                 # true: retrain the best configuration on all of train, score on test
  storage: null                # the study's RDB URL; null: sqlite:///<sweep dir>/optuna.db
  study: null                  # set per trial by the sweeper (src.experiments.optuna_sweeper)
  trial: null                  # the Optuna trial number, set per trial by the sweeper

# Continue the run in hydra.run.dir from checkpoints/last.ckpt (its saved config is reused).
resume: false

# A multirun job refuses to start when src/ or conf/ changed since its sweep began
# (src.experiments.sweep.check_source; docs/experiments.md, Resume).
sweep_source_check: true

# Run records (src.experiments.records; docs/experiments.md, "Run records and campaigns"): with
# results=<campaign>, a job whose record is in <results_root>/<campaign>/runs.jsonl (same
# overrides, seed, src/ + conf/ hash and library versions) is skipped, and a finished job
# appends its record there. results_root: null = $TSREP_RESULTS_ROOT, else <repo>/results.
results: null
results_root: null

checkpoint:
  every_n_steps: 500  # also saved at the end; 0 = only at the end
  every_minutes: 10   # also saved once this many minutes of training passed since the last save (a stop loses at most that); 0 = by steps only

eval:
  after_train: true   # run src.evaluate's downstream tasks at the end of training
  svm_jobs: null      # processes for the SVM grid's 50 fits; null = threads (else the CPU count)
  svm_max_iter: null  # libsvm iterations per fit; null = 10^6 (src.evaluation.classify.MAX_ITER); the reference: 10000000
  svm_kernel: null    # null = precomputed: the RBF kernel matrix formed once by BLAS (same SVM, 10-100x faster on wide features); libsvm: libsvm forms each value, as the reference (src.evaluation.classify.KERNELS)
  plots: true         # t-SNE / ROC / confusion-matrix figures (false: metrics only, faster sweeps)
  # metrics of one's own: {prefix: {_target_: module.fn, _partial_: true, ...}}, fn(z_train,
  # y_train, z_test, y_test, class_names) -> {name: number}, recorded as <prefix>/<name>
  # (src/evaluation/extra_metrics.py; docs/architecture.md, "A new metric")
  metrics: {}

# A fresh run refuses a run folder that already holds a run (resume=true continues it);
# overwrite=true deletes that run's artefacts and trains anew.
overwrite: false

# The last partial batch of an epoch: kept when it holds >= 2 series (false, as the
# reference's drop_last=False); true drops it (this project before issue 16). Under DDP
# partial batches are always dropped (ranks stay in step).
drop_last: false
