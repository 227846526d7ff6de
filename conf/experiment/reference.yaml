# @package _global_
# The reference implementation's choice for every option where ours differs
# (docs/fidelity.md), in one switch; any method and dataset, one run or a multirun:
#   python -m src.train experiment=reference dataset=basicmotions              # one run
#   python -m src.train -m experiment=reference dataset=basicmotions            # 5 seeds
#   python -m src.report outputs/multirun/<time>
# The published datasets (manipulation, wmr, qcat, qcat6, putany) already default to the
# reference's data: the published _std_ values (dataset.standardise=false).
model:
  bank:
    mode: online          # losses/triplet_loss_ts_rep.py loss_mm: positive crops written per batch
    warmup: reference     # loss_mm gets epochs + 1 >= 30: NN positive from epoch index 29
drop_last: false          # scikit_wrappers.py fit_encoder: DataLoader(drop_last=False)
trainer:
  precision: 64-true      # scikit_wrappers.py: encoder.double(), float64 data
eval:
  svm_max_iter: 10000000  # tasks/classification.py: SVC(max_iter=10000000)

report:
  metrics: [cluster/nmi, cluster/silhouette, cluster/dbi, anomaly/f1, anomaly/auroc,
            anomaly/fpr95, classify/acc]

hydra:
  sweeper:
    params:
      seed: range(5)
