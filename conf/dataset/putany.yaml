# The paper's PUTany dataset: ANYmal quadruped feet force/torque, 6 channels x 160 steps,
# 8 terrains, 5739 sequences.
# Files (REFERENCE.md §5): `python -m src.data.download putany` puts them in data/putany/.
name: putany
root: data/putany         # folder of the published .npz files
# test: the hold-out test file (paper Table 4: 3443 / 1147; the val file is unused), as the
# PUTany baselines do: Table 6. val_test: the published val_test file (2296 = val + test),
# which the reference uses for anomaly detection and, with train, for the 10-fold CV of
# Table 7 (all 5739 series): run Table 7 with dataset.eval_split=val_test (docs/experiments.md).
# The CV set is always train + this evaluation split (src.evaluation.classify).
eval_split: test
loader:
  _target_: src.data.published.load_published
  _partial_: true
  dataset: putany
  root: ${..root}
  eval_split: ${..eval_split}
batch_size: 256           # paper Table 9
eval_batch_size: 512
standardise: false       # the published _std_ files are standardised already (as the reference uses them);
                          # true re-standardises with train statistics
zero_padding: false
eval:
  nominal_class: "0"      # paper: class 0 is nominal
  classify: true
  cv10: true              # paper Table 7
