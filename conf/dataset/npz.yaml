# Your own arrays, no code: an .npz file with `data` (N, T, C) and `labels` (N,); shorter
# series are NaN-padded at the end. docs/data.md has a worked example.
#   python -m src.train dataset=npz dataset.path=/path/to/train.npz [dataset.test_path=test.npz]
name: npz
path: null                # required: dataset.path=<file.npz>
test_path: null           # a second .npz for the test set; null = stratified split with a seed
labels: labels            # name of the labels array; null for unlabelled data
loader:
  _target_: src.data.series_files.load_npz
  _partial_: true
  path: ${..path}
  test_path: ${..test_path}
  labels: ${..labels}
  data_key: data
  test_fraction: 0.3
  split_seed: 0
batch_size: 16
eval_batch_size: 256
standardise: true
eval:
  nominal_class: null     # a class name to score anomaly detection against
  classify: true          # set false for unlabelled data (labels: null)
  cv10: false
