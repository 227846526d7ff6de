# @package _global_
# Paper Table 1: clusterability (GMM NMI, Silhouette, DBI) of the train representations of
# the five methods, L = 100, 10 seeds; the report's time column is Table 5's.
#   python -m src.train -m experiment=paper_clustering dataset=<name>
#   python -m src.report outputs/multirun/<time> [--paper]
eval:
  after_train: false      # Table 1 is the clusterability callback's end-of-training score

report:
  metrics: [cluster/nmi, cluster/silhouette, cluster/dbi]

hydra:
  sweeper:
    params:
      model: incr_vae,tloss,tstcc,ts2vec,tsrep
      seed: range(10)
  callbacks:
    sweep:
      _target_: src.experiments.sweep.SweepCallback
