# BorealTC (LaRocque et al. 2024): Husky A200 UGV proprioception on 5 terrains (asphalt,
# flooring, ice, sandy loam, snow). One configuration of dataset=recordings
# (conf/dataset/recordings.yaml, src/data/recordings.py): files imu_XX.csv (wx wy wz ax ay
# az, ~100 Hz) and pro_XX.csv (curL curR velL velR, ~6.5 Hz) in one folder per terrain,
# fused on one grid at `rate` Hz by linear interpolation. A run whose file is missing is
# skipped with a warning and counted in Splits.skipped.
# Files: `python -m src.data.download borealtc` puts the class folders in data/borealtc/.
name: borealtc
root: data/borealtc
sensors: [imu, pro]       # any subset
windows: 1.7              # window duration in s (upstream 1.7, non-overlapping); null = whole runs
partition: null           # s; upstream 5: cut runs into 5 s partitions first, windows inside them
balance: false            # with partition: upstream's class-balancing per-class stride (docs/data.md)
split: run                # run: stratified split of runs (honest) | window_kfold: 5-fold over windows (over partitions if set; leaks)
fold: 0                   # test fold of window_kfold, 0..4
loader:
  _target_: src.data.recordings.load_recordings
  _partial_: true
  name: ${..name}
  root: ${..root}
  sensors: ${..sensors}
  window: ${..windows}
  split: ${..split}
  fold: ${..fold}
  partition: ${..partition}
  balance: ${..balance}
  files: "{sensor}_{recording}"   # imu_00.csv, pro_00.csv in the terrain folder
  columns:
    imu: [wx, wy, wz, ax, ay, az]
    pro: [curL, curR, velL, velR]
  labels: folders
  classes: [ASPHALT, FLOORING, ICE, SANDY_LOAM, SNOW]
  missing: skip           # FLOORING/04, FLOORING/06 and ICE/01 have no IMU file
  download: borealtc      # the hint of a missing class folder
  rate: 50.0              # Hz of the common grid (upstream's windowing counts IMU samples at 100 Hz)
  stride: null            # s between window starts; null = windows (upstream 0.1 with balance)
  span: common            # common: time all sensors cover | imu: the IMU's span (upstream)
  hold: 1.5               # span=imu holds the wheel channels up to 1.32 s past their last sample
  test_fraction: 0.3      # of the runs of each class (split: run)
  split_seed: 0
  n_folds: 5
  progress: false
batch_size: 64            # with windows=null (about 50 train runs) use dataset.batch_size=8
eval_batch_size: 256
standardise: true
eval:
  nominal_class: null     # terrain classification: no nominal class
  classify: true
  cv10: false
