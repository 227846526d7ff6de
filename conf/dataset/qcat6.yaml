# The paper's QCAT-6 dataset (QCAT at one speed): DyRET quadruped, 22 channels
# (feet force/torque 0-11, body IMU 12-21), 6 terrains, 480 walks, zero-padded to 400 steps.
# Files (REFERENCE.md §5): `python -m src.data.download qcat6` puts them in data/qcat6/.
name: qcat6_${.modality}
root: data/qcat6          # folder of the published .npz files
modality: force_imu       # force (channels 0-11) | imu (12-21) | force_imu (all 22)
# val_test: the published val_test file when the archive holds one (the reference's Qcat.py
# reads it), else the val and test files together (paper Table 4: 384 / 96) | test
eval_split: val_test
loader:
  _target_: src.data.published.load_published
  _partial_: true
  dataset: qcat6
  root: ${..root}
  modality: ${..modality}
  eval_split: ${..eval_split}
batch_size: 64            # paper Table 9
eval_batch_size: 512
standardise: false       # the published _std_ files are standardised already (as the reference uses them);
                          # true re-standardises with train statistics
zero_padding: true        # trailing all-zero steps are padding: never in the statistics, kept at 0
eval:
  nominal_class: "0"      # paper: class 0 is nominal
  classify: true
  cv10: false
