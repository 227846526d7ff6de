# @package _global_
# Paper Table 8: TS-Rep's ablations, clusterability of the train representations, 10 seeds.
#   python -m src.train -m experiment=ablation dataset=<name>
#   python -m src.report outputs/multirun/<time> [--paper]
# The five configurations are conf/ablation/*.yaml (what fixed and varying length mean is
# written there); a single run: python -m src.train experiment=ablation ablation=no_nn
defaults:
  - /ablation: fixed_length
  - override /model: tsrep
  - _self_

eval:
  after_train: false      # Table 8 is the clusterability callback's end-of-training score

report:
  metrics: [cluster/nmi, cluster/silhouette, cluster/dbi]

hydra:
  sweeper:
    params:
      ablation: fixed_length,varying_length,overlapping_positive,train_negatives,no_nn
      seed: range(10)
  callbacks:
    sweep:
      _target_: src.experiments.sweep.SweepCallback
