# Your own data, no code: one CSV or Parquet file per series under dataset.root (rows = time
# steps, columns = channels; a `time` column is dropped). docs/data.md has a worked example.
#   python -m src.train dataset=folder dataset.root=/path/to/logs
# root/train/ + root/test/ sub-folders give the split; else a stratified split with a seed.
name: folder
root: null                # required: dataset.root=<folder>
labels: folders           # folders: sub-folder name = class | <file>.csv with columns file,label | null
loader:
  _target_: src.data.series_files.load_folder
  _partial_: true
  root: ${..root}
  labels: ${..labels}
  time_column: time       # dropped when a file has it; null keeps every column
  columns: null           # channel columns to keep, e.g. [fx, fy, fz]; null = all
  test_fraction: 0.3      # without train/ and test/ folders: stratified split
  split_seed: 0
batch_size: 16
eval_batch_size: 256
standardise: true
eval:
  nominal_class: null     # a class name to score anomaly detection against, e.g. normal
  classify: true          # set false for unlabelled data (labels: null)
  cv10: false
