# BasicMotions (aeon bundled): smartwatch accelerometer + gyroscope, 6 channels x 100 steps,
# 4 classes (badminton, running, standing, walking), published split 40 train / 40 test.
name: basicmotions
loader:
  _target_: src.data.aeon_bundled.load_aeon
  _partial_: true
  name: BasicMotions
batch_size: 8
eval_batch_size: 256
standardise: true
eval:
  nominal_class: standing
  classify: true
  cv10: false
