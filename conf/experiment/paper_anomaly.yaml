# @package _global_
# Paper Table 2: one-class SVM anomaly detection (F1, AUROC, FPR at 95 % TPR) on the test set,
# nominal class = dataset.eval.nominal_class, the five methods, L = 100, 10 seeds. The runs
# also hold Table 1's clusterability: python -m src.report <folder> --metrics cluster/
#   python -m src.train -m experiment=paper_anomaly dataset=<name>
#   python -m src.train -m experiment=paper_anomaly dataset=borealtc dataset.eval.nominal_class=ASPHALT
eval:
  after_train: true

report:
  metrics: [anomaly/f1, anomaly/auroc, anomaly/fpr95]

hydra:
  sweeper:
    params:
      model: incr_vae,tloss,tstcc,ts2vec,tsrep
      seed: range(10)
  callbacks:
    sweep:
      _target_: src.experiments.sweep.SweepCallback
      require: [dataset.eval.nominal_class]
