# Recordings of several sensors (src/data/recordings.py; docs/data.md has a worked example):
# each recording a folder of one CSV/Parquet file per sensor with a time column (or one
# file, sensors: null), merged on one grid at `rate` Hz and cut into labelled windows.
#   python -m src.train dataset=recordings dataset.root=/logs dataset.sensors=[imu,motor] \
#     dataset.window=2.0 dataset.stride=0.5 dataset.rate=50
# Durations (window, stride, partition) in s, or in grid steps as '<n>steps' ('100steps').
name: recordings
root: null                # required: dataset.root=<folder>
sensors: null             # [imu, motor, force]: a recording is a folder of imu.csv, motor.csv, ...; null: one file per recording
labels: folders           # folders: class folder | <file>.csv: recording,label or recording,start,end,label (segments) | null
rate: 50.0                # Hz of the common time grid
window: 2.0               # s (or '<n>steps'); null = each whole recording (each segment) is one series
stride: null              # s between window starts; null = window (no overlap)
split: recording          # recording: no recording on both sides | kfold: k-fold over recordings | window_kfold: over windows (LEAKS, docs/data.md)
fold: 0                   # test fold of kfold / window_kfold, 0..n_folds-1
pack: null                # <dir>: stream the recordings into a packed store there (archives larger than memory)
loader:
  _target_: src.data.recordings.load_recordings
  _partial_: true
  name: ${..name}
  root: ${..root}
  sensors: ${..sensors}
  labels: ${..labels}
  rate: ${..rate}
  window: ${..window}
  stride: ${..stride}
  split: ${..split}
  fold: ${..fold}
  pack: ${..pack}
  files: null             # file pattern; null: "{recording}/{sensor}" ("{recording}" without sensors); e.g. "{sensor}_{recording}"
  columns: null           # channel columns, a list (every sensor) or {sensor: [columns]}; null = all but the time
  time_column: time
  time_unit: s            # s | ms | us | ns, of every time column and of the segments CSV
  max_gap: 1.0            # s: a longer step between two samples of a sensor is refused; null = any
  span: common            # common: the time every sensor covers (no extrapolation) | <sensor>: that sensor's span
  hold: 1.0               # s a sensor may be held at its first/last value past its span (span: <sensor>)
  classes: null           # class folders to use, in this order (labels: folders); null = all
  straddle: drop          # drop: windows straddling two labels are left out (counted) | majority
  missing: error          # error | skip: a recording lacking a sensor file (skip warns and lists it)
  partition: null         # s: cut recordings into partitions first, windows inside them (BorealTC upstream)
  balance: false          # with partition: per-class stride balancing the classes (BorealTC upstream)
  test_fraction: 0.3      # of the recordings of each class (split: recording)
  split_seed: 0
  n_folds: 5
  progress: true          # a progress bar over the recordings
batch_size: 32
eval_batch_size: 256
standardise: true
eval:
  nominal_class: null     # a class name to score anomaly detection against, e.g. normal
  classify: true          # set false for unlabelled data (labels: null)
  cv10: false
