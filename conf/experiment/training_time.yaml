# @package _global_
# Paper Table 5: training time of the five methods (train_time_s: the fit's wall time minus
# the time spent scoring clusterability), 10 seeds. Run it with the default (sequential)
# launcher on an otherwise idle machine: parallel jobs slow each other down.
#   python -m src.train -m experiment=training_time dataset=<name>
eval:
  after_train: false

callbacks:
  clusterability:
    every_n_epochs: 0     # score only once, at the end (its time is subtracted anyway)

report:
  metrics: [train_time_s, steps_per_s]

hydra:
  sweeper:
    params:
      model: incr_vae,tloss,tstcc,ts2vec,tsrep
      seed: range(10)
  callbacks:
    sweep:
      _target_: src.experiments.sweep.SweepCallback
