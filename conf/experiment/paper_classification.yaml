# @package _global_
# Paper Tables 3, 6, 7: SVM accuracy on the representations (test set, and 10-fold CV where
# the dataset config sets eval.cv10: qcat, putany), 10 seeds. Configurations:
# conf/classification/*.yaml (TS-Rep L = 100, TS-Rep L = 512 with B = 64, MiniRocket, DTW-1NN).
#   python -m src.train -m experiment=paper_classification dataset=putany           # Tables 6, 7
#   python -m src.train -m experiment=paper_classification dataset=qcat \
#       dataset.modality=force,force_imu classification=tsrep_l100                  # Table 3
defaults:
  - /classification: tsrep_l100
  - _self_

eval:
  after_train: true

report:
  metrics: [classify/acc, classify/cv10_acc]

hydra:
  sweeper:
    params:
      classification: tsrep_l100,tsrep_l512,minirocket,dtw_knn
      seed: range(10)
  callbacks:
    sweep:
      _target_: src.experiments.sweep.SweepCallback
      require: [dataset.eval.classify]
