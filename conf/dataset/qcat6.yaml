# The paper's QCAT-6 dataset (QCAT at one speed): DyRET quadruped, 22 channels
# (feet force/torque 0-11, body IMU 12-21), 6 terrains, 480 walks, zero-padded to 400 steps.
# Files (REFERENCE.md §5): `python -m src.data.download qcat6` puts them in data/qcat6/.
name: qcat6_${.modality}
root: data/qcat6          # folder of the published .npz files
modality: force_imu       # force (channels 0-11) | imu (12-21) | force_imu (all 22)
eval_split: val_test      # val_test: the val and test files together (paper Table 4: 384 / 96) | test
loader:
  _target_: src.data.published.load_published
  _partial_: true
  dataset: qcat6
  root: ${..root}
  modality: ${..modality}
  eval_split: ${..eval_split}
batch_size: 64            # paper Table 9
eval_batch_size: 512
standardise: true
eval:
  nominal_class: "0"      # paper: class 0 is nominal
  classify: true
  cv10: false
