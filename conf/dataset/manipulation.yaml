# The paper's Manipulation dataset (mobile manipulator placing books on a shelf): 84 channels
# (7 joints x position/velocity/acceleration + wrist force/torque), 5 classes (shelf), 121 runs.
# Files (REFERENCE.md §5): `python -m src.data.download manipulation` puts them in data/manipulation/.
name: manipulation_${.variant}
root: data/manipulation   # folder of the published .npz files
variant: fixed            # fixed: resampled to 640 steps | varying: NaN end padding removed
eval_split: val_test      # val_test: the val and test files together (paper Table 4: 100 / 21) | test
loader:
  _target_: src.data.published.load_published
  _partial_: true
  dataset: manipulation
  root: ${..root}
  variant: ${..variant}
  eval_split: ${..eval_split}
batch_size: 8             # paper Table 9
eval_batch_size: 64
standardise: false       # the published _std_ files are standardised already (as the reference uses them);
                          # true re-standardises with train statistics
zero_padding: false
eval:
  nominal_class: "2"      # paper: class 2 is nominal
  classify: true
  cv10: false
