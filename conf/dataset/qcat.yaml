# The paper's QCAT dataset: DyRET quadruped, 6 terrains x 6 speeds, 2880 walks, 22 channels
# (feet force/torque 0-11, body IMU 12-21), zero-padded to 662 steps.
# Files (REFERENCE.md §5): `python -m src.data.download qcat` puts them in data/qcat/.
name: qcat_${.modality}
root: data/qcat           # folder of the published .npz files
modality: force_imu       # force (channels 0-11) | imu (12-21) | force_imu (all 22)
eval_split: val_test      # val_test: the published val_test file (paper Table 4: 2304 / 576) | test
loader:
  _target_: src.data.published.load_published
  _partial_: true
  dataset: qcat
  root: ${..root}
  modality: ${..modality}
  eval_split: ${..eval_split}
batch_size: 256           # paper Table 9
eval_batch_size: 512
standardise: false       # the published _std_ files are standardised already (as the reference uses them);
                          # true re-standardises with train statistics
zero_padding: true        # trailing all-zero steps are padding: never in the statistics, kept at 0
eval:
  nominal_class: "0"      # paper: class 0 is nominal
  classify: true
  cv10: true              # paper Table 6: 10-fold CV accuracy over train + evaluation set
